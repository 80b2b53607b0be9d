"""The promp_predictor node in-process: real rclpy and DDS in a domain of its own (see conftest.py)."""

import itertools
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import rclpy
import yaml
from builtin_interfaces.msg import Time
from conftest import ros_domain_id
from rcl_interfaces.msg import Parameter as ParameterMessage
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from promp_predictor_ros import subscription_thread
from promp_predictor_ros.bagtools import (
    NODE_NAMESPACE,
    movements_from_bag,
    open_bag,
    read_markers,
    read_multi_arrays,
    read_observations,
    replay_offline,
)
from promp_predictor_ros.core import PARAMETERS, ProMPLibrary
from promp_predictor_ros.core.timing import TIMING_PARAMETERS, make_timed_predictor
from promp_predictor_ros.messages import TIME_SEC_RANGE, time_message
from promp_predictor_ros.node import INPUT_QOS, PARAMS_FILE_KEY, PredictorNode, main, params_file_text
from promp_predictor_ros.node_interface import (
    ARRAY_TOPICS,
    DIAGNOSTICS_TOPIC,
    DIAGNOSTICS_TYPE,
    INPUT_MESSAGE_TYPES,
    INPUT_TOPIC,
    LEARNING_SERVICES,
    LEARNING_TOPIC,
    LEARNING_TOPIC_NAME,
    NODE_NAME,
    PREDICTION_TOPICS,
    SERVICES,
    TIMING_FIELDS,
    InputType,
    message_class,
    prediction_topics,
)
from promp_predictor_ros.session import DROP_REASONS, NUMERIC_DEFAULTS, NUMERIC_PARAMETERS, PredictionSession
from promp_predictor_ros.subscription_thread import InputPath

ROOT = Path(__file__).resolve().parent.parent
ARM_LIBRARY = ROOT / "config" / "arm_library.npz"
JOINTS = [f"joint{i}" for i in range(1, 8)]
HOME = [0.0, -0.6, 0.0, -2.0, 0.0, 1.6, 0.8]
TIMEOUT = 10.0
#: Observations in flight at once: well within the depth of the node's input queue.
BATCH = INPUT_QOS.depth // 2
_namespaces = itertools.count()


class Harness:
    """A PredictorNode and a probe node that feeds it and records what it publishes, on one executor.

    The probe subscribes to the array topics and to ``extra_topics`` (names of other prediction topics).
    """

    def __init__(self, context, overrides: dict, extra_topics=()):
        namespace = f"/test_node_{next(_namespaces)}"
        self.node = PredictorNode(context=context, namespace=namespace,
                                  parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        self.probe = Node("probe", namespace=namespace, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)
        message_type = message_class(INPUT_MESSAGE_TYPES[self.node.session.input_type])
        self.publisher = self.probe.create_publisher(message_type, INPUT_TOPIC, INPUT_QOS)
        self.received = {}
        reliable = QoSProfile(depth=10000)
        topics = (*ARRAY_TOPICS, *extra_topics)
        for topic in topics:
            self.received[topic] = []
            self.probe.create_subscription(message_class(PREDICTION_TOPICS[topic].type), f"{NODE_NAME}/{topic}",
                                           self.received[topic].append, reliable)
        self.diagnostics = []
        self.probe.create_subscription(message_class(DIAGNOSTICS_TYPE), DIAGNOSTICS_TOPIC, self._on_diagnostics, 10)
        self.spin_until(lambda: self.publisher.get_subscription_count() > 0
                        and all(self.node.count_subscribers(f"{namespace}/{NODE_NAME}/{t}") > 0 for t in topics))

    def _on_diagnostics(self, array):
        self.diagnostics += [s for s in array.status if s.hardware_id == self.node.get_fully_qualified_name()]

    def spin_until(self, condition, timeout=TIMEOUT):
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError("timed out waiting for the node")
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def feed(self, *messages):
        """Publish observations and spin until the node has handled them all and its means have arrived.

        At most ``BATCH`` are in flight at once, fewer than the node's input queue keeps, so none is lost.
        """
        for start in range(0, len(messages), BATCH):
            batch = messages[start:start + BATCH]
            target = self.node.session.counts["received"] + len(batch)
            for message in batch:
                self.publisher.publish(message)
            self.spin_until(lambda target=target: self._handled(target))

    def _handled(self, target) -> bool:
        """Whether the node has handled ``target`` samples and its means have arrived. Under the node's sample
        lock, so that no sample is half handled (counted received, not yet published)."""
        with self.node._lock:
            counts = self.node.session.counts
            return counts["received"] == target and len(self.received["mean"]) == counts["published"]

    def call(self, service_type, name, request):
        client = self.probe.create_client(service_type, f"{NODE_NAME}/{name}")
        assert client.wait_for_service(timeout_sec=TIMEOUT)
        future = client.call_async(request)
        self.spin_until(future.done)
        self.probe.destroy_client(client)
        return future.result()

    def set_parameter(self, name, value):
        """``ros2 param set``: the node's SetParameters service; returns its SetParametersResult."""
        message = ParameterMessage(name=name, value=Parameter(name, value=value).get_parameter_value())
        return self.call(SetParameters, "set_parameters", SetParameters.Request(parameters=[message])).results[0]

    def close(self):
        self.executor.remove_node(self.node)
        self.executor.remove_node(self.probe)
        self.node.destroy_node()
        self.probe.destroy_node()
        self.executor.shutdown()


@pytest.fixture
def harness_factory(ros_context):
    made = []

    def make(overrides=None, **kwargs):
        harness = Harness(ros_context, {"library_path": str(ARM_LIBRARY), **(overrides or {})}, **kwargs)
        made.append(harness)
        return harness

    yield make
    for harness in made:
        harness.close()


def joint_state(stamp: float, positions=HOME, names=JOINTS) -> JointState:
    message = JointState(name=list(names), position=[float(p) for p in positions])
    message.header.stamp = time_message(stamp)
    return message


def unpack(array_message) -> np.ndarray:
    """A Float64MultiArray as an ndarray, read through its layout."""
    shape = [dim.size for dim in array_message.layout.dim]
    return np.asarray(array_message.data)[array_message.layout.data_offset:].reshape(shape)


# ------------------------------------------------------------------ parameters
def test_parameters_are_declared_with_descriptions_and_ranges(harness_factory):
    node = harness_factory().node
    horizon, forgetting, library_path = node.describe_parameters(["horizon", "forgetting_factor", "library_path"])
    assert (horizon.integer_range[0].from_value, horizon.integer_range[0].to_value) == (2, 100000)
    assert forgetting.floating_point_range[0].to_value == 1.0 and "Eq. 5" in forgetting.description
    assert library_path.read_only
    defaults = {spec.name: NUMERIC_DEFAULTS[spec.name] for spec in (*PARAMETERS["library"], *TIMING_PARAMETERS)}
    assert node.session.predictor.params == defaults
    assert node.get_parameter("forgetting_factor").value == defaults["forgetting_factor"]


#: A parameter whose range is open at its low end: the low end passes the FloatingPointRange, the core refuses it.
OPEN_LOW = next(spec for spec in NUMERIC_PARAMETERS.values() if spec.low_open and not spec.integer)


@pytest.mark.parametrize("name, value, reason", [
    ("approach_decay", -1.0, "approach_decay"),     # outside the declared FloatingPointRange
    (OPEN_LOW.name, OPEN_LOW.low, OPEN_LOW.range_text()),
    ("horizon", 1, "horizon"),
    ("method", "magic", "library, baseline"),
    ("start_mode", "never", "service"),
    ("library_path", "/elsewhere.npz", "read-only"),
    ("band_sigma", "wide", "must be a number"),
    ("input_thread", False, "read-only"),
    ("speed_min", 0.01, "speed_min"),                 # outside the declared FloatingPointRange
    ("speed_candidates", 2, "speed_candidates"),
    ("speed_max", 1.0, "parameter 'speed_min' (1) must be below 'speed_max' (1)"),   # with speed_min:=1 given
    ("timing_interval", "often", "parameter 'timing_interval' must be a number in [0, 0.1], got 'often'"),
])
def test_bad_parameter_values_are_refused_with_a_reason_and_the_old_value_stays(harness_factory, name, value, reason):
    harness = harness_factory({"speed_min": 1.0} if name == "speed_max" else {})
    before = harness.node.get_parameter(name).value
    session_before = dict(harness.node.session.parameters)
    result = harness.set_parameter(name, value)
    assert not result.successful
    assert reason in result.reason
    assert harness.node.get_parameter(name).value == before
    assert harness.node.session.parameters == session_before


@pytest.mark.parametrize("refused", [("speed_max", 1.0), ("learning_merge_distance", 5.0)])
def test_an_atomic_parameter_set_that_is_refused_changes_no_parameter(harness_factory, refused):
    """The session refusing one value of an atomic set (speed_min not below speed_max) or learning refusing one
    (merge distance above the add distance) leaves the other one's value too: learning's own callback had
    applied 'learning: off' before the session refused the set."""
    harness = harness_factory({"speed_min": 1.0})
    learning = ParameterMessage(name="learning", value=Parameter("learning", value="off").get_parameter_value())
    other = ParameterMessage(name=refused[0], value=Parameter(refused[0], value=refused[1]).get_parameter_value())
    session_before = dict(harness.node.session.parameters)
    result = harness.call(SetParametersAtomically, "set_parameters_atomically",
                          SetParametersAtomically.Request(parameters=[learning, other])).result
    assert not result.successful
    assert harness.node.get_parameter("learning").value == "suggest"
    assert harness.node.learning.learning.learner.mode == "suggest"
    assert harness.node.session.parameters == session_before
    assert harness.set_parameter("learning", "off").successful
    assert harness.node.learning.learning.learner.mode == "off"


def test_floating_point_parameters_take_integers_as_ros2_param_set_sends_them(harness_factory):
    harness = harness_factory()
    assert harness.set_parameter("band_sigma", 3).successful                # INTEGER 3, as `ros2 param set` sends
    assert harness.node.session.parameters["band_sigma"] == 3.0
    assert isinstance(harness.node.session.parameters["band_sigma"], float)
    assert harness.set_parameter("approach_decay", 7).successful
    assert harness.node.session.predictor.params["approach_decay"] == 7.0
    result = harness.set_parameter("band_sigma", 1000)
    assert not result.successful and "band_sigma" in result.reason


def test_floating_point_parameters_take_integers_at_start_up_as_ros2_run_p_gives_them(harness_factory):
    harness = harness_factory({"band_sigma": 3, "duration": 2})            # -p band_sigma:=3 is an INTEGER
    assert harness.node.session.parameters["band_sigma"] == 3.0
    assert isinstance(harness.node.session.parameters["duration"], float)
    assert harness.node.session.duration == 2.0


def test_good_parameter_values_apply_live(harness_factory):
    harness = harness_factory()
    assert harness.set_parameter("approach_decay", 3.5).successful
    assert harness.set_parameter("horizon", 40).successful
    assert harness.node.session.predictor.params["approach_decay"] == 3.5
    harness.feed(joint_state(100.0))
    assert unpack(harness.received["mean"][-1]).shape == (40, 7)
    assert harness.set_parameter("method", "baseline").successful
    assert harness.node.session.predictor.method == "baseline"
    assert harness.set_parameter("speed_prior_std", 0.3).successful           # a timing parameter: rebuilt
    assert harness.node.session.predictor.timing["speed_prior_std"] == 0.3
    assert harness.set_parameter("duration", 4).successful
    assert harness.node.session.duration == 4.0


# -------------------------------------------------------------------- services
def test_reset_starts_a_new_movement(harness_factory):
    harness = harness_factory({"overrun": 0.0})
    duration = harness.node.session.duration
    harness.feed(joint_state(100.0))
    harness.feed(joint_state(100.0 + 1.5 * duration))                    # past phase 1: the movement ends
    harness.feed(joint_state(100.0 + 1.6 * duration))
    assert harness.node.session.counts == {"received": 3, "processed": 1, "published": 1, "idle": 2, "movements": 1}
    response = harness.call(Trigger, "reset", Trigger.Request())
    assert response.success and "new" in response.message
    harness.feed(joint_state(50.0))                                      # reset also forgets the last stamp
    assert harness.node.session.counts["movements"] == 2
    assert harness.node.session.movement_start == 50.0
    assert len(harness.received["mean"]) == 2


def test_a_sample_that_ends_one_movement_and_starts_the_next_is_logged_for_both(harness_factory, capfd):
    harness = harness_factory({"start_mode": "first_sample", "overrun": 0.0})
    duration = harness.node.session.duration
    harness.feed(joint_state(100.0))
    harness.feed(joint_state(100.0 + 1.5 * duration))                    # past phase 1: ends and restarts
    expected = ("movement 1 started", "movement 1 ended (overrun)", "movement 2 started")
    log, deadline = "", time.monotonic() + 10.0
    while not all(line in log for line in expected) and time.monotonic() < deadline:   # the sample thread logs
        time.sleep(0.05)
        log += capfd.readouterr().err
    assert all(line in log for line in expected), log
    assert "movement 2 ended" not in log


def test_reload_with_a_bad_file_keeps_the_old_library(harness_factory, tmp_path):
    library_path = tmp_path / "library.npz"
    shutil.copy(ARM_LIBRARY, library_path)
    harness = harness_factory({"library_path": str(library_path)})
    old = harness.node.session.library
    library_path.write_bytes(b"\x00 this is not a library")
    response = harness.call(Trigger, "reload_library", Trigger.Request())
    assert not response.success
    assert "kept the old library" in response.message and "library.npz" in response.message
    assert harness.node.session.library is old
    harness.feed(joint_state(100.0))
    assert len(harness.received["mean"]) == 1                            # still predicting
    shutil.copy(ARM_LIBRARY, library_path)
    response = harness.call(Trigger, "reload_library", Trigger.Request())
    assert response.success and "3 primitives" in response.message
    assert harness.node.session.library is not old


def test_reload_loads_outside_the_sample_lock_while_samples_keep_flowing(harness_factory, tmp_path, monkeypatch):
    library_path = tmp_path / "library.npz"
    shutil.copy(ARM_LIBRARY, library_path)
    harness = harness_factory({"library_path": str(library_path), "start_mode": "first_sample"})
    assert harness.node.input_path == InputPath.THREAD
    session = harness.node.session
    harness.feed(joint_state(100.0))
    real_load = ProMPLibrary.load
    during_load = []

    def slow_load(path):
        """Publish samples and wait until the sample thread has taken them, then load."""
        before = session.counts["processed"]
        for k in range(1, 21):
            harness.publisher.publish(joint_state(100.0 + 0.01 * k, np.add(HOME, 0.001 * k)))
        deadline = time.monotonic() + TIMEOUT
        while session.counts["processed"] < before + 20 and time.monotonic() < deadline:
            time.sleep(0.01)
        during_load.append(session.counts["processed"] - before)
        return real_load(path)

    monkeypatch.setattr(ProMPLibrary, "load", staticmethod(slow_load))
    response = harness.call(Trigger, "reload_library", Trigger.Request())
    assert response.success
    assert during_load == [20]                          # processed while the file was loading
    harness.spin_until(lambda: len(harness.received["mean"]) == 21)
    harness.feed(joint_state(200.0))
    assert session.counts["movements"] == 2


@pytest.mark.parametrize("suffix", [".npz", ".yaml"])
def test_every_hostile_library_file_on_reload_is_refused_in_one_line_and_predictions_go_on(harness_factory,
                                                                                            tmp_path, suffix):
    from hostile_libraries import base_library, build_corpus

    corpus = [hostile for hostile in build_corpus(tmp_path) if hostile.path.suffix == suffix]
    assert len(corpus) > 20
    library_path = tmp_path / f"library{suffix}"
    base_library().save(library_path)
    harness = harness_factory({"library_path": str(library_path), "start_mode": "first_sample"})
    old = harness.node.session.library
    stamp = 100.0
    for hostile in corpus:
        shutil.copy(hostile.path, library_path)
        response = harness.call(Trigger, "reload_library", Trigger.Request())
        assert not response.success, hostile.name
        assert response.message.startswith("kept the old library: ") and "\n" not in response.message
        assert library_path.name in response.message and hostile.expected in response.message, hostile.name
        assert harness.node.session.library is old
        stamp += 0.01
        harness.feed(joint_state(stamp, [0.1, 0.2], ["x", "y"]))
    assert len(harness.received["mean"]) == len(corpus)
    assert all(np.isfinite(unpack(message)).all() for message in harness.received["mean"])


@pytest.mark.parametrize("error, reason", [
    (ValueError("observation beyond max_deviation"), "out_of_range"),
    (np.linalg.LinAlgError("the innovation matrix of Eq. 15 is not positive definite"), "predictor_error"),
    (FloatingPointError("overflow"), "predictor_error"),
])
def test_a_predictor_failure_drops_the_sample_and_the_node_goes_on(harness_factory, capfd, error, reason):
    harness = harness_factory({"start_mode": "first_sample"})
    harness.feed(*a_movement(10))
    predictor = harness.node.session.predictor.predictor                 # the method under the timing layer
    real = predictor.update_phases                                       # what the timing layer feeds

    def failing_once(phases, y, time_prior=None):
        predictor.update_phases = real
        raise error

    predictor.update_phases = failing_once
    harness.feed(*a_movement(10, start=100.2))
    session = harness.node.session
    assert session.drops[reason] == 1 and sum(session.drops.values()) == 1
    assert session.counts["processed"] == 19 and len(harness.received["mean"]) == 19
    assert not harness.node.input_failure.done()
    log = capfd.readouterr().err
    detail = str(error) if reason == "out_of_range" else f"{type(error).__name__}: {error}"
    assert f"dropped a sample ({DROP_REASONS[reason]}): {detail}" in log
    assert ("movement 1 ended (predictor_error)" in log and "movement 2 started" in log) == (reason != "out_of_range")
    harness.spin_until(lambda: any(kv.key == f"dropped_{reason}" and kv.value == "1"
                                   for status in harness.diagnostics for kv in status.values), timeout=3.0)


def test_movements_ending_for_different_reasons_are_logged_without_ending_the_node(harness_factory, capfd):
    harness = harness_factory({"start_mode": "first_sample", "overrun": 0.0})
    duration = harness.node.session.duration
    for k in range(3):
        start = 100.0 + 2.0 * duration * k
        harness.feed(joint_state(start), joint_state(start + 0.01))
        predictor = harness.node.session.predictor.predictor             # the method under the timing layer
        real = predictor.update_phases

        def failing_once(phases, y, time_prior=None, predictor=predictor, real=real):
            predictor.update_phases = real
            raise FloatingPointError("overflow")

        predictor.update_phases = failing_once                                  # ends with predictor_error (a warning)
        harness.feed(joint_state(start + 0.02))
        harness.feed(joint_state(start + 0.03), joint_state(start + 1.5 * duration))    # ends by overrun (info)
    log = capfd.readouterr().err
    assert log.count("ended (predictor_error)") == 3 and log.count("ended (overrun)") == 3
    assert not harness.node.input_failure.done()


def test_a_joint_state_of_1e300_does_not_end_the_node(harness_factory):
    harness = harness_factory({"start_mode": "first_sample"})
    harness.feed(*a_movement(5))
    for k, value in enumerate((1e300, -1e300, 1e300)):
        harness.feed(joint_state(100.1 + 0.001 * k, [value] * 7))
    harness.feed(*a_movement(10, start=100.2))
    session = harness.node.session
    assert session.drops["out_of_range"] + session.drops["predictor_error"] == 3
    assert not harness.node.input_failure.done()
    assert len(harness.received["mean"]) == session.counts["published"] == 15
    assert all(np.isfinite(unpack(message)).all() for message in harness.received["mean"])


def test_reload_warns_again_when_joint_names_differ_from_the_library(harness_factory, capfd):
    harness = harness_factory({"joint_names": JOINTS[::-1]})
    assert harness.call(Trigger, "reload_library", Trigger.Request()).success
    assert capfd.readouterr().err.count("differ from the library's DoF names") == 2     # start-up and reload


# ------------------------------------------------------------------- bad input
def test_bad_samples_are_dropped_counted_and_reported(harness_factory):
    harness = harness_factory({"joint_names": JOINTS})
    harness.feed(joint_state(100.0))
    bad = [
        joint_state(100.01, [np.nan, *HOME[1:]]),                        # NaN
        joint_state(100.02, [np.inf, *HOME[1:]]),                        # Inf
        joint_state(100.03, HOME[:6], JOINTS[:6]),                       # joint7 missing
        joint_state(100.04, HOME[:6], JOINTS),                           # 7 names, 6 positions
        joint_state(99.0),                                               # stamp goes backwards
    ]
    for message in bad:
        harness.feed(message)                                            # one by one: the stamp check sees order
    harness.feed(joint_state(100.05))
    drops = harness.node.session.drops
    assert drops == {**dict.fromkeys(DROP_REASONS, 0), "non_finite": 2, "missing_joint": 1, "length_mismatch": 1,
                     "stamp_not_increasing": 1}
    assert harness.node.session.counts["processed"] == 2 and len(harness.received["mean"]) == 2
    def first_status_with_every_sample():         # its window holds the last (good) sample's update
        return next((status for status in harness.diagnostics
                     if any(kv.key == "received" and kv.value == "7" for kv in status.values)), None)

    harness.spin_until(first_status_with_every_sample, timeout=3.0)
    values = {kv.key: kv.value for kv in first_status_with_every_sample().values}
    assert values["dropped_non_finite"] == "2" and values["dropped_missing_joint"] == "1"
    assert values["dropped_length_mismatch"] == "1" and values["dropped_stamp_not_increasing"] == "1"
    assert values["received"] == "7" and values["processed"] == "2"
    assert values["kernel"] == harness.node.session.predictor.kernel == "compiled"
    assert float(values["update_latency_median_ms"]) > 0.0
    assert float(values["input_rate_hz"]) > 0.0


def test_stamp_to_publish_latency_is_reported_from_the_node_clock(harness_factory):
    harness = harness_factory()
    sent = []
    for i in range(5):
        now = harness.node.get_clock().now().nanoseconds
        sent.append(now)
        harness.feed(joint_state(now * 1e-9, np.add(HOME, 0.01 * i)))
    harness.spin_until(lambda: any(kv.key == "processed" and kv.value == "5"
                                   for status in harness.diagnostics for kv in status.values))
    seen_by = harness.node.get_clock().now().nanoseconds
    status = next(status for status in harness.diagnostics
                  if any(kv.key == "processed" and kv.value == "5" for kv in status.values))
    values = {kv.key: kv.value for kv in status.values}
    median, p99, largest = (float(values[f"stamp_to_publish_{s}_ms"]) for s in ("median", "p99", "max"))
    assert 0.0 < median <= p99 <= largest <= (seen_by - sent[0]) * 1e-6


@pytest.mark.parametrize("input_thread", [True, False])
def test_a_failure_while_taking_samples_is_logged_and_ends_the_node(harness_factory, capfd, input_thread):
    harness = harness_factory({"input_thread": input_thread})
    calls = []

    def broken(message):
        calls.append(message)
        raise RuntimeError("the session broke")

    harness.node.session.step_message = broken
    harness.publisher.publish(joint_state(100.0))
    harness.spin_until(harness.node.input_failure.done)
    assert isinstance(harness.node.input_failure.result(), RuntimeError)
    assert "taking samples failed, the node stops predicting: RuntimeError: the session broke" in capfd.readouterr().err
    harness.publisher.publish(joint_state(101.0))
    harness.spin_for(0.3)
    assert len(calls) == 1                                               # no sample reaches the session after it


@pytest.mark.parametrize("input_thread", [True, False])
def test_a_publish_into_a_context_shut_down_meanwhile_is_no_failure(ros_context, capfd, input_thread):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_context.get_domain_id())
    harness = Harness(context, {"library_path": str(ARM_LIBRARY), "input_thread": input_thread})
    try:
        def shut_down_then_fail(message):                              # as SIGINT during a publish
            rclpy.shutdown(context=context)
            raise RuntimeError("Failed to publish: publisher's context is invalid")

        harness.node.session.step_message = shut_down_then_fail
        harness.publisher.publish(joint_state(100.0))
        deadline = time.monotonic() + TIMEOUT
        while context.ok():
            assert time.monotonic() < deadline
            if input_thread:
                time.sleep(0.01)
            else:
                harness.executor.spin_once(timeout_sec=0.01)
        time.sleep(0.2)
        assert not harness.node.input_failure.done()
        assert "taking samples failed" not in capfd.readouterr().err
    finally:
        harness.node.destroy_node()
        harness.probe.destroy_node()
        rclpy.try_shutdown(context=context)


# ------------------------------------------------------------------ input path
def test_the_pinned_rclpy_has_the_internals_the_sample_thread_needs():
    assert subscription_thread.missing_internals() is None


@pytest.mark.parametrize("input_thread, path, logged", [
    (True, "thread", "taken by a thread of their own"),
    (False, "executor", "taken by the executor (input_thread false)"),
])
def test_the_input_path_is_logged_at_start_up_and_reported_in_diagnostics(harness_factory, capfd, input_thread,
                                                                          path, logged):
    harness = harness_factory({"input_thread": input_thread})
    log = capfd.readouterr().err
    assert logged in log and "executor takes the samples (slower)" not in log
    harness.spin_until(lambda: harness.diagnostics, timeout=3.0)
    values = {kv.key: kv.value for kv in harness.diagnostics[-1].values}
    assert values["input_path"] == path and "input_fallback_reason" not in values


class _RefusingWaitSet:
    """A wait set whose constructor takes other arguments, as pybind11 refuses a changed signature."""

    def __init__(self, *args):
        raise TypeError("__init__(): incompatible constructor arguments")

    def clear_entities(self):
        """Never reached."""

    add_subscription = wait = clear_entities


def _without_wait_set():
    real = subscription_thread.rclpy_implementation
    return SimpleNamespace(Subscription=real.Subscription, Context=real.Context)


def _with_refusing_wait_set():
    return SimpleNamespace(**vars(_without_wait_set()), WaitSet=_RefusingWaitSet)


def a_movement(n=30, start=100.0):
    return [joint_state(start + 0.02 * k, np.add(HOME, 0.004 * k)) for k in range(n)]


def offline_means(session, messages):
    """The means an offline session like ``session`` gives for ``messages``, in order."""
    offline = PredictionSession(session.library, start_mode=session.parameters["start_mode"])
    return [outcome.prediction.mean for outcome in map(offline.step_message, messages) if outcome.publish]


@pytest.mark.parametrize("internals, reason", [
    (_without_wait_set, "rclpy's C extension has no WaitSet"),
    (_with_refusing_wait_set, "rclpy's wait set refused the subscription: TypeError: __init__(): incompatible"),
])
def test_without_usable_rclpy_internals_the_executor_takes_the_samples(harness_factory, capfd, monkeypatch,
                                                                       internals, reason):
    monkeypatch.setattr(subscription_thread, "rclpy_implementation", internals())
    harness = harness_factory()
    node = harness.node
    assert node.input_path == InputPath.EXECUTOR
    log = capfd.readouterr().err
    assert log.count("input_thread is true, but the executor takes the samples (slower)") == 1 and reason in log
    assert "taken by the executor (rclpy's internals did not allow a thread)" in log
    assert [s.topic_name for s in node.subscriptions].count(f"{node.get_namespace()}/{INPUT_TOPIC}") == 1
    messages = a_movement()
    harness.feed(*messages)
    for message, mean in zip(harness.received["mean"], offline_means(node.session, messages), strict=True):
        np.testing.assert_allclose(unpack(message), mean, rtol=1e-12, atol=1e-12)
    harness.spin_until(lambda: harness.diagnostics, timeout=3.0)
    values = {kv.key: kv.value for kv in harness.diagnostics[-1].values}
    assert values["input_path"] == "executor" and reason in values["input_fallback_reason"]


def test_when_take_message_misbehaves_while_running_the_executor_takes_over(harness_factory, capfd, monkeypatch):
    real = subscription_thread.rclpy_implementation

    class TakesBareMessages:
        """take_message returns the message alone instead of (message, info)."""

        __enter__, __exit__ = real.Subscription.__enter__, real.Subscription.__exit__

        @staticmethod
        def take_message(handle, message_type, raw):
            taken = real.Subscription.take_message(handle, message_type, raw)
            return None if taken is None else taken[0]

    monkeypatch.setattr(subscription_thread, "rclpy_implementation",
                        SimpleNamespace(WaitSet=real.WaitSet, Context=real.Context, Subscription=TakesBareMessages))
    harness = harness_factory({"start_mode": "first_sample"})
    node = harness.node
    assert node.input_path == InputPath.THREAD
    harness.publisher.publish(joint_state(90.0))                         # taken by the thread, which stops
    harness.spin_until(lambda: node.input_path == InputPath.EXECUTOR)
    log = capfd.readouterr().err
    assert log.count("input_thread is true, but the executor takes the samples (slower): take_message returned a "
                     "JointState, not a tuple of a JointState and its info") == 1
    assert not node.input_failure.done() and node.session.counts["received"] == 0
    # A new publisher matches only the executor's subscription: nothing is sent before it listens.
    harness.publisher = harness.probe.create_publisher(JointState, INPUT_TOPIC, INPUT_QOS)
    harness.spin_until(lambda: harness.publisher.get_subscription_count() == 1)
    messages = a_movement()
    harness.feed(*messages)
    assert node.session.counts["received"] == len(messages)
    for message, mean in zip(harness.received["mean"], offline_means(node.session, messages), strict=True):
        np.testing.assert_allclose(unpack(message), mean, rtol=1e-12, atol=1e-12)


def test_the_node_publishes_subscribes_and_serves_the_interface_names_and_types(harness_factory):
    node = harness_factory().node
    namespace = node.get_namespace()

    def by_node(query):
        return {name: types for name, types in query(NODE_NAME, namespace)}

    expected = {f"{namespace}/{NODE_NAME}/{name}": [topic.type]
                for name, topic in {**prediction_topics(InputType.JOINT_STATE),
                                    LEARNING_TOPIC_NAME: LEARNING_TOPIC}.items()}
    published = by_node(node.get_publisher_names_and_types_by_node)
    assert {name: types for name, types in published.items() if name.startswith(f"{namespace}/")} == expected
    assert published[DIAGNOSTICS_TOPIC] == [DIAGNOSTICS_TYPE]
    assert by_node(node.get_subscriber_names_and_types_by_node)[f"{namespace}/{INPUT_TOPIC}"] == [
        INPUT_MESSAGE_TYPES[InputType.JOINT_STATE]]
    services = by_node(node.get_service_names_and_types_by_node)
    assert {name: services[f"{namespace}/{NODE_NAME}/{name}"] for name in {**SERVICES, **LEARNING_SERVICES}} == {
        name: [service_type] for name, service_type in {**SERVICES, **LEARNING_SERVICES}.items()}


# ------------------------------------------------------------------ what is sent
def test_published_arrays_have_labelled_row_major_layouts(harness_factory):
    harness = harness_factory({"band_sigma": 3.0, "display_rate": 0.0},
                              extra_topics=("trajectory", "markers"))
    harness.feed(joint_state(100.0))
    harness.feed(joint_state(100.5, np.add(HOME, 0.05)))
    harness.spin_until(lambda: len(harness.received["markers"]) == 2 and len(harness.received["trajectory"]) == 2)
    mean_message = harness.received["mean"][-1]
    time_dim, dof_dim = mean_message.layout.dim
    assert (time_dim.label, time_dim.size, time_dim.stride) == ("time", 100, 700)
    assert (dof_dim.label, dof_dim.size, dof_dim.stride) == ("dof", 7, 7)
    assert mean_message.layout.data_offset == 0 and len(mean_message.data) == 700
    mean, variance = unpack(mean_message), unpack(harness.received["variance"][-1])
    lower, upper = unpack(harness.received["lower"][-1]), unpack(harness.received["upper"][-1])
    np.testing.assert_allclose(upper - mean, 3.0 * np.sqrt(variance))
    np.testing.assert_allclose(mean - lower, 3.0 * np.sqrt(variance))
    phase = unpack(harness.received["phase"][-1])
    np.testing.assert_allclose(phase, np.linspace(0.0, 1.0, 100))
    coefficients = harness.received["coefficients"][-1]
    assert [(d.label, d.size, d.stride) for d in coefficients.layout.dim] == [("primitive", 3, 45),
                                                                             ("coefficient", 15, 15)]
    assert unpack(coefficients)[:, 0].sum() == pytest.approx(1.0)        # contributions d_n
    timing = harness.received["timing"][-1]
    assert [(d.label, d.size, d.stride) for d in timing.layout.dim] == [("timing", 5, 5)]
    observed, speed, duration, duration_std, remaining = unpack(timing)
    assert remaining == pytest.approx(duration - 0.5) and duration_std > 0 and speed > 0
    trajectory = harness.received["trajectory"][-1]
    assert trajectory.joint_names == JOINTS
    assert (trajectory.header.stamp.sec, trajectory.header.stamp.nanosec) == (100, 500_000_000)
    ahead = phase > observed
    assert len(trajectory.points) == ahead.sum()
    offsets = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in trajectory.points]
    # the estimated times: from the sample's phase to 1 in the remaining time
    np.testing.assert_allclose(offsets, (phase[ahead] - observed) / (1.0 - observed) * remaining, atol=1e-9)
    np.testing.assert_allclose([p.positions for p in trajectory.points], mean[ahead])
    markers = harness.received["markers"][-1].markers
    assert {(m.ns, m.id) for m in markers} == {(ns, j) for ns in ("mean", "band", "label") for j in range(7)}
    assert all(m.header.frame_id == "world" for m in markers)


def expected_timing(prediction) -> list:
    """``TIMING_FIELDS`` of a prediction in time, as ~/timing should hold them."""
    return [prediction.observed_phase, prediction.speed, prediction.duration, prediction.duration_std,
            max(prediction.duration - prediction.observed_time, 0.0)]


def test_the_timing_topic_and_diagnostics_hold_the_movements_timing(harness_factory):
    harness = harness_factory({"start_mode": "first_sample"})
    messages = a_movement(40)
    harness.feed(*messages)
    offline = PredictionSession(harness.node.session.library, start_mode="first_sample")
    outcomes = [offline.step_message(message) for message in messages]
    harness.spin_until(lambda: len(harness.received["timing"]) == len(outcomes))
    for message, outcome in zip(harness.received["timing"], outcomes):
        assert [(d.label, d.size, d.stride) for d in message.layout.dim] == [("timing", len(TIMING_FIELDS),
                                                                              len(TIMING_FIELDS))]
        assert unpack(message).tolist() == expected_timing(outcome.prediction)
    last = outcomes[-1].prediction
    harness.diagnostics.clear()
    harness.spin_until(lambda: harness.diagnostics, timeout=3.0)
    values = {kv.key: kv.value for kv in harness.diagnostics[-1].values}
    assert values["timing"] == "estimated" and values["in_movement"] == "True"
    assert (values["phase"], values["speed"], values["duration_s"], values["duration_std_s"]) == tuple(
        f"{number:.4g}" for number in (last.observed_phase, last.speed, last.duration, last.duration_std))
    # A fixed duration: phase t / duration, no spread, the speed relative to the library's mean duration.
    assert harness.set_parameter("duration", 4.0).successful
    assert harness.call(Trigger, "reset", Trigger.Request()).success
    harness.feed(joint_state(200.0), joint_state(201.0, np.add(HOME, 0.01)))
    harness.spin_until(lambda: len(harness.received["timing"]) == len(outcomes) + 2)
    phase, speed, duration, duration_std, remaining = unpack(harness.received["timing"][-1])
    assert (phase, duration, duration_std, remaining) == (0.25, 4.0, 0.0, 3.0)
    assert speed == pytest.approx(harness.node.session.library.duration / 4.0)
    harness.diagnostics.clear()
    harness.spin_until(lambda: harness.diagnostics, timeout=3.0)
    values = {kv.key: kv.value for kv in harness.diagnostics[-1].values}
    assert values["timing"] == "fixed 4 s" and values["duration_s"] == "4"
    assert harness.call(Trigger, "reset", Trigger.Request()).success
    harness.diagnostics.clear()
    harness.spin_until(lambda: harness.diagnostics, timeout=3.0)
    assert {kv.key: kv.value for kv in harness.diagnostics[-1].values}["duration_s"] == "n/a"


def test_point_input_publishes_a_path_and_markers_in_the_input_frame(harness_factory, tmp_path):


    planar = ProMPLibrary.train({"line": [np.c_[np.linspace(0.0, 0.1, 60), np.linspace(0.0, 0.05, 60)]] * 3},
                                n_basis=10, timestamps={"line": [np.linspace(0.0, 2.0, 60)] * 3}, dof_names=["x", "y"])
    planar.save(tmp_path / "planar.npz")
    harness = harness_factory({"library_path": str(tmp_path / "planar.npz"), "input_type": "point",
                               "point_axes": "xy", "display_rate": 0.0},
                              extra_topics=("path", "markers"))
    message = message_class(INPUT_MESSAGE_TYPES[InputType.POINT])()
    message.header.stamp, message.header.frame_id = time_message(7.25), "table"
    message.point.x, message.point.y, message.point.z = 0.0, 0.0, 0.3
    harness.feed(message)
    harness.spin_until(lambda: harness.received["path"] and harness.received["markers"])
    path = harness.received["path"][0]
    mean, phase = unpack(harness.received["mean"][0]), unpack(harness.received["phase"][0])
    duration = unpack(harness.received["timing"][0])[TIMING_FIELDS.index("duration")]
    assert duration == pytest.approx(2.0, rel=0.2)                            # the estimate at the first sample
    assert path.header.frame_id == "table" and (path.header.stamp.sec, path.header.stamp.nanosec) == (7, 250_000_000)
    positions = np.array([(p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in path.poses])
    np.testing.assert_allclose(positions, np.c_[mean, np.full(len(mean), 0.3)])      # z from the observed point
    stamps = [p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in path.poses]
    np.testing.assert_allclose(stamps, 7.25 + phase * duration, atol=1e-6)
    markers = harness.received["markers"][0].markers
    assert [(m.ns, m.type) for m in markers] == [("mean", 4), ("band", 5)]          # LINE_STRIP, LINE_LIST
    assert all(m.header.frame_id == "table" for m in markers)
    assert len(markers[1].points) == 2 * 2 * len(mean)                               # a bar per axis and phase


def test_a_point_movement_at_the_end_of_the_stamp_range_publishes_saturated_path_stamps(harness_factory, tmp_path):
    planar = ProMPLibrary.train({"line": [np.c_[np.linspace(0.0, 0.1, 60), np.linspace(0.0, 0.05, 60)]] * 3},
                                n_basis=10, timestamps={"line": [np.linspace(0.0, 2.0, 60)] * 3}, dof_names=["x", "y"])
    planar.save(tmp_path / "planar.npz")
    harness = harness_factory({"library_path": str(tmp_path / "planar.npz"), "input_type": "point",
                               "display_rate": 0.0}, extra_topics=("path",))
    message = message_class(INPUT_MESSAGE_TYPES[InputType.POINT])()
    message.header.stamp.sec, message.header.stamp.nanosec = TIME_SEC_RANGE[1], 0
    harness.feed(message)
    harness.spin_until(lambda: harness.received["path"])
    stamps = [(p.header.stamp.sec, p.header.stamp.nanosec) for p in harness.received["path"][0].poses]
    assert stamps[0] == (TIME_SEC_RANGE[1], 0) and stamps[-1] == (TIME_SEC_RANGE[1], 999_999_999)
    assert not harness.node.input_failure.done()
    assert time_message(-2.0**40) == Time(sec=TIME_SEC_RANGE[0], nanosec=0)
    assert time_message(12.25) == Time(sec=12, nanosec=250_000_000)


# --------------------------------------------------------------------- replays
def bag_messages(bag: Path, topic: str, message_type) -> list:
    """The bag's messages of ``topic`` as the rclpy messages they were recorded as."""
    with open_bag(bag) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [deserialize_message(raw, message_type) for _, _, raw in reader.messages(connections=connections)]


BAGS = {
    "arm": dict(bag="arm_test", topic="/joint_states",
                overrides={"library_path": str(ROOT / "config" / "arm_library.npz"),
                           "input_type": InputType.JOINT_STATE}),
    "point": dict(bag="point_test", topic="/tool_tip",
                  overrides={"library_path": str(ROOT / "config" / "point_library.yaml"), "input_type": InputType.POINT,
                             "point_axes": "xyz"}),
}


@pytest.mark.parametrize("input_thread", [True, False])
@pytest.mark.parametrize("name", sorted(BAGS))
def test_bag_replay_through_the_node_equals_the_offline_replay(harness_factory, tmp_path, name, input_thread):
    """start_mode motion (back-dated starts) and live timing: the node over DDS publishes what
    ``promp-predictor replay`` writes offline, the stamped trajectory or path with its estimated times too."""
    case = BAGS[name]
    input_type = case["overrides"]["input_type"]
    bag = ROOT / "bags" / case["bag"]
    messages = bag_messages(bag, case["topic"], message_class(INPUT_MESSAGE_TYPES[input_type]))
    overrides = {**case["overrides"], "start_mode": "motion", "input_thread": input_thread}
    (stamped,) = (topic_name for topic_name, topic in prediction_topics(input_type).items()
                  if topic.input_type is not None)                       # trajectory or path
    harness = harness_factory(overrides, extra_topics=(stamped,))
    assert harness.node.input_path == (InputPath.THREAD if input_thread else InputPath.EXECUTOR)

    library = harness.node.session.library
    offline = replay_offline(bag, library, tmp_path / "offline", topic=case["topic"], parameters=overrides)
    written = {topic: read_multi_arrays(tmp_path / "offline", f"{NODE_NAMESPACE}/{topic}") for topic in ARRAY_TOPICS}
    stamped_type = message_class(PREDICTION_TOPICS[stamped].type)
    displayed = bag_messages(tmp_path / "offline", f"{NODE_NAMESPACE}/{stamped}", stamped_type)
    harness.feed(*messages)
    harness.spin_until(lambda: len(harness.received[stamped]) == len(displayed)
                       and all(len(harness.received[topic]) == len(written[topic]) for topic in ARRAY_TOPICS))

    session = harness.node.session
    assert session.counts["received"] == len(messages)
    assert sum(session.drops.values()) == 0
    assert session.counts == offline.counts
    n_movements = sum(m.text.startswith("start:") for m in read_markers(bag, "/movement_markers"))
    # Each marked movement starts one movement, and a second when it overruns the duration the session
    # expects: at most the three draws at 0.7x speed of the library movements (make_bags.py TEST_SPEEDS).
    assert n_movements <= session.counts["movements"] <= n_movements + 3
    assert session.counts["published"] == session.counts["processed"] == len(harness.received["mean"])
    for topic in ARRAY_TOPICS:
        for message, array in zip(harness.received[topic], written[topic], strict=True):
            np.testing.assert_allclose(unpack(message), array, rtol=1e-12, atol=1e-12, err_msg=topic)
    assert harness.received[stamped] == displayed                          # stamps, times, positions


def test_the_node_over_dds_equals_the_core_with_live_timing_on_a_bag(harness_factory):
    """Each marked movement of the arm's test bag, the node reset before it, against a timed core fed
    ``observe(stamp - first stamp, values)``: means, variances, the horizon's times and ~/timing, exactly."""
    bag = ROOT / "bags" / "arm_test"
    harness = harness_factory({"overrun": 10.0}, extra_topics=("trajectory",))
    library = harness.node.session.library
    messages = bag_messages(bag, "/joint_states", JointState)
    log_times = [observation.log_time for observation in read_observations(bag, "/joint_states")]
    movements, _ = movements_from_bag(bag, "/joint_states", "/movement_markers", dof_names=library.dof_names)
    core = make_timed_predictor("library", library, calibration=True)
    expected = []
    for movement in movements:
        core.reset()
        indices = np.searchsorted(log_times, movement.log_times)
        expected += [core.observe(stamp - movement.stamps[0], values)
                     for stamp, values in zip(movement.stamps, movement.values)]
        assert harness.call(Trigger, "reset", Trigger.Request()).success
        harness.feed(*[messages[k] for k in indices])
    session = harness.node.session
    assert session.counts["movements"] == len(movements) and sum(session.drops.values()) == 0
    assert len(harness.received["mean"]) == len(expected) == session.counts["published"]
    harness.spin_until(lambda: len(harness.received["variance"]) == len(harness.received["timing"]) == len(expected))
    speeds = {round(prediction.speed, 1) for prediction in expected}
    assert len(speeds) > 1                                                # the estimate moves, it is not fixed
    for k, prediction in enumerate(expected):
        np.testing.assert_allclose(unpack(harness.received["mean"][k]), prediction.mean, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(unpack(harness.received["variance"][k]), prediction.variance, rtol=1e-12,
                                   atol=1e-15)
        assert unpack(harness.received["timing"][k]).tolist() == expected_timing(prediction)
    harness.spin_until(lambda: harness.received["trajectory"])
    trajectory = harness.received["trajectory"][0]                       # the first sample's (always displayed)
    offsets = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in trajectory.points]
    first = expected[0]
    np.testing.assert_allclose(offsets, first.time[first.phase > first.observed_phase] - first.observed_time,
                               atol=1e-9)


def test_parameter_overrides_from_the_params_file_are_loaded(ros_context):
    params = ROOT / "config" / "predictor.yaml"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_context.get_domain_id(),
               args=["predictor_node", "--ros-args", "--params-file", str(params), "-p", "horizon:=33",
                     "-p", f"library_path:={ARM_LIBRARY}"])
    try:
        node = PredictorNode(context=context)
        assert node.session.predictor.params["horizon"] == 33
        assert node.session.parameters["start_mode"] == "service"
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_start_up_objects_are_frozen_out_of_the_garbage_collector():
    import gc

    from promp_predictor_ros.node import freeze_start_up_objects

    try:
        freeze_start_up_objects()
        assert gc.get_freeze_count() > 1000                # what the imports made
    finally:
        gc.unfreeze()


def test_params_file_holds_the_declared_defaults():
    text = (ROOT / "config" / "predictor.yaml").read_text(encoding="utf-8")
    assert text == params_file_text(), (
        "config/predictor.yaml is not the defaults the node declares; regenerate it: "
        ".venv/bin/python -m promp_predictor_ros.node --write-params config/predictor.yaml")
    values = yaml.safe_load(text)[PARAMS_FILE_KEY]["ros__parameters"]
    assert {name: values[name] for name in NUMERIC_PARAMETERS} == NUMERIC_DEFAULTS
    assert (values["method"], values["start_mode"], values["input_type"]) == ("library", "service", "joint_state")


def test_help_prints_usage_without_ros(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["predictor_node", "--help"])
    assert exit_info.value.code == 0
    usage = capsys.readouterr().out
    for word in ("~/mean", "~/reset", "~/reload_library", "/diagnostics", "forgetting_factor", "start_mode"):
        assert word in usage


def test_bad_library_at_start_up_exits_2_with_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain_id()))
    bad = tmp_path / "bad.yaml"
    bad.write_text("primitives: 3\n")
    code = main(["predictor_node", "--ros-args", "-p", f"library_path:={bad}"])
    assert code == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "bad.yaml" in error[0] and error[0].startswith("predictor_node: error:")


def test_sigint_stops_the_node_cleanly():
    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain_id()), "PYTHONUNBUFFERED": "1"}
    process = subprocess.Popen([sys.executable, "-m", "promp_predictor_ros.node", "--ros-args",
                                "-p", f"library_path:={ARM_LIBRARY}"], env=env, stdin=subprocess.DEVNULL,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        started = process.stdout.readline()
        assert "3 primitives" in started, started
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=TIMEOUT)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 0
    assert "Traceback" not in output and "KeyboardInterrupt" not in output
