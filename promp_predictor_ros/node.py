"""The ``promp_predictor`` ROS 2 node: a thin shell around :class:`~promp_predictor_ros.session.PredictionSession`.

It subscribes to ``observations`` (``sensor_msgs/JointState`` or
``geometry_msgs/PointStamped``), feeds every message to the session and
publishes what :func:`~promp_predictor_ros.messages.prediction_messages`
builds. :mod:`~promp_predictor_ros.node_interface` names its topics, services
and their types; run ``predictor_node --help`` for them and the parameters.
"""

from __future__ import annotations

import argparse
import difflib
import gc
import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions, install_signal_handlers
from rclpy.task import Future
from rclpy.utilities import remove_ros_args

from .cli_support import write_text_atomically
from .core import LibraryFormatError, Method, ProMPLibrary
from .core.predictors import KERNEL_VARIABLE
from .messages import prediction_messages
from .node_command import SignalGuard, StartUpInterrupted, main, program_name, report
from .node_interface import (
    DIAGNOSTICS_TOPIC,
    DIAGNOSTICS_TYPE,
    FULLY_QUALIFIED_NODE_NAME,
    INPUT_MESSAGE_TYPES,
    INPUT_TOPIC,
    LEARNING_SERVICES,
    NODE_NAME,
    PREDICTION_TOPICS,
    SERVICES,
    InputType,
    message_class,
    prediction_topics,
)
from .node_learning import NODE_LEARNING_PARAMETERS, NodeLearning, learning_parameter_entries
from .package_share import PACKAGE
from .session import (
    CHOICES,
    DROP_REASONS,
    NUMERIC_DEFAULTS,
    NUMERIC_PARAMETERS,
    EndReason,
    PredictionSession,
    StartMode,
    Status,
)
from .subscription_thread import InputPath, ThreadOrExecutorSubscription

DEFAULT_LIBRARY = "config/arm_library.npz"
DIAGNOSTICS_PERIOD = 1.0
#: Seconds between two checks of which output topics have subscribers (only those are built).
LISTENER_REFRESH = 0.1
#: Least seconds between two warnings about dropped samples of one reason.
WARNING_PERIOD = 2.0
#: The key of the parameter file the node writes: every node name and namespace.
PARAMS_FILE_KEY = "/**"
#: Parameters rclpy itself may be given that this node does not declare.
IGNORED_OVERRIDE_PREFIXES = ("qos_overrides.", "use_sim_time", "start_type_description_service")

RCLError = rclpy_implementation.RCLError
#: What rclpy raises for ROS arguments it cannot parse (a bad --params-file, -p, -r ...).
ROS_ARGUMENT_ERRORS = (RCLError, rclpy_implementation.UnknownROSArgsError)
#: Sensor-data QoS (best effort, volatile) with a deeper queue than its default 5: 1 s of samples at
#: 1 kHz, so that a stall (a library reload, a slow first update) is caught up rather than lost.
INPUT_QOS = QoSProfile(history=qos_profile_sensor_data.history, depth=1000,
                       reliability=qos_profile_sensor_data.reliability,
                       durability=qos_profile_sensor_data.durability)


def _choices_text(name: str) -> str:
    return "; ".join(f"'{value}': {meaning}" for value, meaning in CHOICES[name].items())


@dataclass(frozen=True)
class NonNumericParameter:
    """A parameter that is not a number: default (None: unset), description, whether fixed at start-up."""

    default: object
    description: str
    read_only: bool = False


#: The node's non-numeric parameters (the numeric ones are ``session.NUMERIC_PARAMETERS``).
#: ``library_path`` is read-only but re-read by ``~/reload_library``.
NON_NUMERIC_PARAMETERS = {
    "library_path": NonNumericParameter(DEFAULT_LIBRARY, "library file (.npz or .yaml); a relative path is looked "
                                                         "up in the working directory, then in the package's share "
                                                         "directory", read_only=True),
    "input_type": NonNumericParameter(InputType.JOINT_STATE, f"message type of '{INPUT_TOPIC}': "
                                                             f"{' or '.join(InputType)}", read_only=True),
    "joint_names": NonNumericParameter(None, "joint_state input: joints to predict, in this order; unset or empty "
                                             "takes the library's DoF names (a message without one of them is "
                                             "dropped), or, for a library whose DoFs have no names, every joint "
                                             "of the message in message order", read_only=True),
    "point_axes": NonNumericParameter("xy", "point input: the coordinates to predict, e.g. 'xy'", read_only=True),
    "input_thread": NonNumericParameter(True, "take the samples in a thread of their own, which costs less per "
                                              "sample than the executor; false: the executor takes them. Without "
                                              "the rclpy internals the thread needs, the executor takes them anyway",
                                        read_only=True),
    "frame_id": NonNumericParameter("world", "frame of ~/path and ~/markers when the input header has no frame_id"),
    "method": NonNumericParameter(Method.LIBRARY, _choices_text("method")),
    "start_mode": NonNumericParameter(StartMode.SERVICE, _choices_text("start_mode")),
}


def resolve_library_path(path: str) -> Path:
    """``path`` as given when it exists or is absolute, else inside the installed package's share directory.

    Raises
    ------
    LibraryFormatError
        When a relative ``path`` is in neither, naming both places.
    """
    candidate = Path(path).expanduser()
    if candidate.is_absolute() or candidate.exists():
        return candidate
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        share = Path(get_package_share_directory(PACKAGE))
    except (ImportError, PackageNotFoundError, ValueError, OSError) as error:   # OSError: AMENT_PREFIX_PATH unset
        share, why = None, f"{type(error).__name__}: {error}"
    if share is not None and (share / candidate).exists():
        return share / candidate
    try:
        here = os.getcwd()
    except OSError as error:                                                      # the working directory is gone
        here = f"unknown ({error.strerror})"
    if share is not None:
        raise LibraryFormatError(f"{path}: no such file in the working directory {here} or in {share}")
    raise LibraryFormatError(f"{path}: no such file in the working directory {here} (and no installed package "
                             f"share directory to look in: {why})")


def _ros_value(spec, value):
    """``value`` of a core ParameterSpec as the ROS parameter holds it: bool, int or float."""
    return bool(value) if spec.boolean else int(value) if spec.integer else float(value)


def _descriptor(spec) -> ParameterDescriptor:
    """A ParameterDescriptor with the range of a core ParameterSpec.

    A floating-point parameter is typed dynamically, so that ``ros2 param set ... band_sigma 3`` (an
    INTEGER to ROS) is not refused by rclpy's type check: the session converts and range-checks it.
    """
    descriptor = ParameterDescriptor(description=f"{spec.description}; range {spec.range_text()}",
                                     dynamic_typing=not (spec.integer or spec.boolean))
    if spec.boolean:
        return descriptor
    if spec.integer:
        descriptor.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
    else:
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high),
                                                              step=0.0)]
    return descriptor


class PredictorNode(Node):
    """Predicts, after every observation, how the movement under way continues.

    Parameters
    ----------
    ready : callable, optional
        Called once the node is up, right before it logs so.
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Raises
    ------
    LibraryFormatError, ValueError
        When the library cannot be loaded or the parameters do not fit it.
    """

    def __init__(self, ready=None, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        values = self._declare_parameters()
        self._library_path = values.pop("library_path")
        self._frame_id = values.pop("frame_id")
        input_thread = values.pop("input_thread")
        library = ProMPLibrary.load(resolve_library_path(self._library_path))
        self.session = PredictionSession(library, input_type=values.pop("input_type"),
                                         joint_names=values.pop("joint_names"),
                                         point_axes=values.pop("point_axes"), **values)
        self._check_joint_names(library)

        self._outputs = {name: self.create_publisher(message_class(topic.type), f"~/{name}", 10)
                         for name, topic in prediction_topics(self.session.input_type).items()}
        self._diagnostics = self.create_publisher(message_class(DIAGNOSTICS_TYPE), DIAGNOSTICS_TOPIC, 10)
        handlers = {"reset": self._on_reset, "reload_library": self._on_reload_library}
        for name, service_type in SERVICES.items():
            self.create_service(message_class(service_type), f"~/{name}", handlers[name])
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics)

        self._drop_loggers = {reason: self.get_logger().get_child(reason) for reason in DROP_REASONS}
        self._latencies = []
        self._stamp_latencies = []
        self._listened, self._listened_at = set(), -math.inf
        self._window_start = time.monotonic()
        self._window_counts = dict(self.session.counts)
        self._window_drops = dict(self.session.drops)
        # The samples may come in on a thread of their own (see subscription_thread); the session is shared
        # with the executor's callbacks (services, parameters, diagnostics) under this lock.
        self._lock = threading.Lock()
        self.learning = NodeLearning(self, self.session, self._lock, resolve_library_path(self._library_path),
                                     _descriptor)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        #: Done, with the exception, if taking samples failed (the node then does not predict any more).
        self.input_failure = Future()
        self._input = ThreadOrExecutorSubscription(
            self, message_class(INPUT_MESSAGE_TYPES[self.session.input_type]), INPUT_TOPIC, self._on_observation,
            INPUT_QOS, thread=input_thread, on_error=self._on_input_error, on_fallback=self._on_input_fallback)
        if ready is not None:
            ready()
        self.get_logger().info(
            f"library {self._library_path}: {len(library)} primitives ({', '.join(library.names)}) x "
            f"{library.n_dofs} DoFs, {library.duration:.3g} s, {self._duration_text()}; method {self.session.method} "
            f"({self.session.predictor.kernel} kernel), start_mode {self.session.parameters['start_mode']}, "
            f"input {self.session.input_type}{self._joints_text()}, taken by {self._input_path_text()}")

    # --------------------------------------------------------------- parameters
    def _declare_parameters(self) -> dict:
        for name, parameter in NON_NUMERIC_PARAMETERS.items():
            default = Parameter.Type.STRING_ARRAY if parameter.default is None else parameter.default
            self.declare_parameter(name, default, ParameterDescriptor(description=parameter.description,
                                                                      read_only=parameter.read_only))
        for name, spec in NUMERIC_PARAMETERS.items():
            self.declare_parameter(name, _ros_value(spec, NUMERIC_DEFAULTS[name]), _descriptor(spec))
        self._warn_about_undeclared_parameters()
        values = {name: self.get_parameter_or(name).value
                  for name in (*NON_NUMERIC_PARAMETERS, *NUMERIC_PARAMETERS)}
        values["joint_names"] = values["joint_names"] or ()                  # unset: every joint
        return values

    def _warn_about_undeclared_parameters(self) -> None:
        """Warn of each parameter given for this node (params file, ``-p``) that it does not declare."""
        declared = [*NON_NUMERIC_PARAMETERS, *NUMERIC_PARAMETERS, *NODE_LEARNING_PARAMETERS]
        for name in sorted(set(self._parameter_overrides) - set(declared)):
            if name.startswith(IGNORED_OVERRIDE_PREFIXES):
                continue
            closest = difflib.get_close_matches(name, declared, n=1)
            hint = f" (did you mean '{closest[0]}'?)" if closest else ""
            self.get_logger().warning(f"parameter '{name}' is not a parameter of this node{hint}; it is ignored")

    def _check_joint_names(self, library: ProMPLibrary) -> None:
        names = self.session.joint_names
        if self.session.input_type == InputType.JOINT_STATE and names and tuple(names) != tuple(library.dof_names):
            self.get_logger().warning(f"joint_names {list(names)} differ from the library's DoF names "
                                      f"{list(library.dof_names)}: joint i is predicted with DoF i")

    def _duration_text(self) -> str:
        duration = self.session.parameters["duration"]
        return f"duration fixed at {duration:g} s" if duration else "duration estimated online"

    def _joints_text(self) -> str:
        if self.session.input_type != InputType.JOINT_STATE:
            return f" (axes {self.session.point_axes})"
        joints = self.session.selected_joints
        return f" (joints {', '.join(joints)})" if joints else " (every joint, in message order)"

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """The node's one parameter callback: every value of the set is checked before any applies (a set of
        several, ``set_parameters_atomically``, applies whole or not at all)."""
        changes = {p.name: p.value for p in parameters if p.name in CHOICES or p.name in NUMERIC_PARAMETERS}
        try:
            apply_learning = self.learning.prepare_parameters(parameters)
            with self._lock:
                self.session.configure(**changes)
                apply_learning()
        except ValueError as error:
            return SetParametersResult(successful=False, reason=str(error))
        for parameter in parameters:
            if parameter.name == "frame_id":
                self._frame_id = parameter.value
        if changes:
            self.get_logger().info("parameters changed: " + ", ".join(f"{k}={v}" for k, v in changes.items()))
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ samples
    def _on_observation(self, message) -> None:
        with self._lock:
            self._handle_observation(message)

    def _handle_observation(self, message) -> None:
        begin = time.perf_counter()
        outcome = self.session.step_message(message)
        self.learning.observe(outcome)
        movements = self.session.counts["movements"]
        # The sample that ends a movement may start the next. (One call site per severity: rclpy refuses a
        # call site whose severity changes.)
        if outcome.ended == EndReason.PREDICTOR_ERROR:
            self.get_logger().warning(f"movement {movements - outcome.started} ended ({outcome.ended})")
        elif outcome.ended:
            self.get_logger().info(f"movement {movements - outcome.started} ended ({outcome.ended})")
        if outcome.status == Status.DROPPED:
            self._drop_loggers[outcome.reason].warning(
                f"dropped a sample ({DROP_REASONS[outcome.reason]}): {outcome.detail}; "
                f"{self.session.drops[outcome.reason]} dropped for this reason so far",
                throttle_duration_sec=WARNING_PERIOD)
            return
        if outcome.started:
            self.get_logger().info(f"movement {movements} started")
        if outcome.publish:
            point = message.point if self.session.input_type == InputType.POINT else None
            messages = prediction_messages(self.session, outcome, message.header, self._frame_id, point,
                                           self._listened_topics())
            for name, built in messages.items():
                self._outputs[name].publish(built)
            stamp = message.header.stamp
            self._stamp_latencies.append(self.get_clock().now().nanoseconds
                                         - (stamp.sec * 1_000_000_000 + stamp.nanosec))
        if outcome.prediction is not None:
            self._latencies.append(time.perf_counter() - begin)

    def _listened_topics(self) -> set:
        """The outputs with subscribers (checked every LISTENER_REFRESH s, not per sample)."""
        now = time.monotonic()
        if now - self._listened_at >= LISTENER_REFRESH:
            self._listened = {name for name, publisher in self._outputs.items() if publisher.get_subscription_count()}
            self._listened_at = now
        return self._listened

    def _on_input_error(self, error: Exception) -> None:
        self.get_logger().fatal(f"taking samples failed, the node stops predicting: {type(error).__name__}: {error}")
        self.input_failure.set_result(error)

    def _on_input_fallback(self, reason: str) -> None:
        self.get_logger().warning(f"input_thread is true, but the executor takes the samples (slower): {reason}")

    @property
    def input_path(self) -> InputPath:
        """Who takes the samples: a thread of their own or the executor."""
        return self._input.path

    def _input_path_text(self) -> str:
        if self._input.path is InputPath.THREAD:
            return "a thread of their own"
        return "the executor" + (" (rclpy's internals did not allow a thread)" if self._input.fallback_reason
                                 else " (input_thread false)")

    def destroy_node(self) -> None:
        """Stop the sample thread, then destroy the node."""
        self._input.stop()
        super().destroy_node()

    # ----------------------------------------------------------------- services
    def _on_reset(self, request, response):
        with self._lock:
            self.learning.before_reset()
            self.session.reset()
        response.success = True
        response.message = ("movement reset; the next sample starts a new one"
                            if self.session.parameters["start_mode"] != StartMode.MOTION
                            else "movement reset; the next motion after a rest starts a new one")
        self.get_logger().info(response.message)
        return response

    def _on_reload_library(self, request, response):
        """Load and check the library outside the sample lock (samples go on meanwhile), then swap it in."""
        try:
            path = resolve_library_path(self._library_path)
            prepared = self.session.prepare_library(path)
            with self._lock:
                library = self.session.use_library(prepared)
                self.learning.reloaded(library)
        except LibraryFormatError as error:
            return self._reload_failed(response, str(error))
        except Exception as error:                 # whatever else loading raised: the old library stays
            return self._reload_failed(response, f"{self._library_path}: {type(error).__name__}: {error}")
        self._check_joint_names(library)
        response.success = True
        response.message = (f"loaded {path}: {len(library)} primitives ({', '.join(library.names)}) x "
                            f"{library.n_dofs} DoFs, {library.duration:.3g} s{self._joints_text()}")
        self.get_logger().info(response.message)
        return response

    def _reload_failed(self, response, reason: str):
        response.success = False
        response.message = f"kept the old library: {reason}"
        self.get_logger().error(response.message)
        return response

    # -------------------------------------------------------------- diagnostics
    def diagnostic_status(self) -> DiagnosticStatus:
        """Counts since start-up, and input rate and latencies over the last period."""
        with self._lock:
            return self._diagnostic_status()

    def _diagnostic_status(self) -> DiagnosticStatus:
        now = time.monotonic()
        elapsed = max(now - self._window_start, 1e-9)
        session = self.session
        received = session.counts["received"] - self._window_counts["received"]
        dropped = sum(session.drops.values()) - sum(self._window_drops.values())
        latencies = np.array(self._latencies) * 1e3
        stamp_latencies = np.array(self._stamp_latencies) * 1e-6
        values = {
            "method": session.method,
            "kernel": session.predictor.kernel,
            "start_mode": session.parameters["start_mode"],
            "library": self._library_path,
            "in_movement": str(session.in_movement),
            **_timing_values(session.last_prediction, session.parameters["duration"]),
            "input_path": self._input.path,
            **({"input_fallback_reason": self._input.fallback_reason} if self._input.fallback_reason else {}),
            **{name: str(count) for name, count in session.counts.items()},
            **{f"dropped_{reason}": str(count) for reason, count in session.drops.items()},
            "input_rate_hz": f"{received / elapsed:.1f}",
            "update_latency_median_ms": f"{np.median(latencies):.3f}" if latencies.size else "n/a",
            "update_latency_max_ms": f"{latencies.max():.3f}" if latencies.size else "n/a",
            **_latency_values("stamp_to_publish", stamp_latencies),
            **self.learning.diagnostic_values(),
        }
        if dropped:
            level, text = DiagnosticStatus.WARN, f"dropped {dropped} of {received} samples in the last {elapsed:.1f} s"
        elif session.in_movement:
            level, text = DiagnosticStatus.OK, "predicting"
        else:
            level, text = DiagnosticStatus.OK, "waiting for a movement"
        self._window_start, self._latencies, self._stamp_latencies = now, [], []
        self._window_counts, self._window_drops = dict(session.counts), dict(session.drops)
        return DiagnosticStatus(level=level, name=f"{self.get_name()}: prediction", message=text,
                                hardware_id=self.get_fully_qualified_name(),
                                values=[KeyValue(key=k, value=v) for k, v in values.items()])

    def _publish_diagnostics(self) -> None:
        array = DiagnosticArray(status=[self.diagnostic_status()])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)


def _timing_values(prediction, fixed: float) -> dict:
    """The movement's timing after its last sample as diagnostic values (n/a outside a movement)."""
    values = {"timing": f"fixed {fixed:g} s" if fixed else "estimated"}
    names = ("phase", "speed", "duration_s", "duration_std_s")
    if prediction is None:
        return {**values, **dict.fromkeys(names, "n/a")}
    numbers = (prediction.observed_phase, prediction.speed, prediction.duration, prediction.duration_std)
    return {**values, **{name: f"{number:.4g}" for name, number in zip(names, numbers)}}


def _latency_values(name: str, milliseconds: np.ndarray) -> dict:
    """Median, p99 and max of ``milliseconds`` as diagnostic values ``{name}_{median,p99,max}_ms``."""
    if not milliseconds.size:
        return {f"{name}_{statistic}_ms": "n/a" for statistic in ("median", "p99", "max")}
    return {f"{name}_median_ms": f"{np.median(milliseconds):.3f}",
            f"{name}_p99_ms": f"{np.percentile(milliseconds, 99):.3f}",
            f"{name}_max_ms": f"{milliseconds.max():.3f}"}


def usage() -> str:
    """What ``predictor_node --help`` prints."""
    lines = [
        f"Topics (relative to the node, ~ = {FULLY_QUALIFIED_NODE_NAME}):",
        f"  in   {INPUT_TOPIC:<20}{' or '.join(INPUT_MESSAGE_TYPES.values())} (sensor-data QoS, "
        f"depth {INPUT_QOS.depth})",
    ]
    for name, topic in PREDICTION_TOPICS.items():
        only = f" ({topic.input_type} input)" if topic.input_type else ""
        lines.append(f"  out  ~/{name:<18}{topic.type}, {topic.description}{only}")
    lines += [
        f"  out  {DIAGNOSTICS_TOPIC:<20}{DIAGNOSTICS_TYPE}, every {DIAGNOSTICS_PERIOD:g} s: counts, drops, "
        "kernel, input path, latencies, the movement's phase, speed and duration estimate",
        "Services: " + ", ".join(f"~/{name} ({service_type})"
                                 for name, service_type in {**SERVICES, **LEARNING_SERVICES}.items()),
        f"Environment: {KERNEL_VARIABLE}=auto|compiled|numpy chooses the library method's kernel (default auto)",
        "Parameters (set with --ros-args -p NAME:=VALUE or --params-file FILE):",
    ]
    for name, parameter in NON_NUMERIC_PARAMETERS.items():
        default = "unset" if parameter.default is None else json.dumps(parameter.default)
        lines.append(f"  {name}{' (read-only)' if parameter.read_only else ''}: {parameter.description} "
                     f"(default {default})")
    lines += [f"  {name}: {spec.description} (default {json.dumps(_ros_value(spec, NUMERIC_DEFAULTS[name]))}, "
              f"range {spec.range_text()})" for name, spec in NUMERIC_PARAMETERS.items()]
    lines += [f"  {name}: {text} (default {json.dumps(value)})" for name, value, text in learning_parameter_entries()]
    return "\n".join(lines)


def params_file_text() -> str:
    """A ``--params-file`` YAML of every parameter at its default, each with its description as a comment."""
    def entry(name, value, text):
        return [f"    # {text}", f"    {name}: {json.dumps(value)}"]

    lines = [f"# Defaults of the {NODE_NAME} node, written by `predictor_node --write-params FILE`.",
             "#   ros2 run promp_predictor_ros predictor_node --ros-args --params-file config/predictor.yaml",
             "# Keyed /** so that it applies to the node under any name and namespace (-r __node:=..., launch files).",
             f"{PARAMS_FILE_KEY}:", "  ros__parameters:"]
    for name, parameter in NON_NUMERIC_PARAMETERS.items():
        text = ("read-only: " if parameter.read_only else "") + parameter.description
        if parameter.default is None:
            lines += [f"    # {text}", f"    # {name}: []"]
        else:
            lines += entry(name, parameter.default, text)
    for name, spec in NUMERIC_PARAMETERS.items():
        value = _ros_value(spec, NUMERIC_DEFAULTS[name])
        lines += entry(name, value, f"{spec.description}; range {spec.range_text()}")
    for name, value, text in learning_parameter_entries():
        lines += entry(name, value, text)
    return "\n".join(lines) + "\n"


def interrupt(process: subprocess.Popen, timeout: float) -> int:
    """Stop a node process as Ctrl-C would (SIGINT); kill it if it is still running after ``timeout`` s.

    Returns its exit status (0 for a clean stop).
    """
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    return process.returncode


def freeze_start_up_objects() -> None:
    """Keep the garbage collector's full collections off what start-up made (numba, rclpy, the library).

    Frozen (``gc.freeze``), those objects are not scanned again: a full collection while the node runs
    scans only what it allocated since.
    """
    gc.collect()
    gc.freeze()


def write_params_file(path: str) -> None:
    """Write :func:`params_file_text` to ``path`` atomically (:func:`~.cli_support.write_text_atomically`)."""
    write_text_atomically(path, params_file_text())


def run(argv, guard: SignalGuard) -> int:
    """Start the node and run it until SIGINT or SIGTERM (the ``predictor_node`` command's body).

    ``--help`` prints the usage without touching ROS. Every start-up failure (bad
    arguments or parameters, a library that cannot be read, a signal while
    starting, see :mod:`~promp_predictor_ros.node_command`) ends with one line on
    stderr and status 2 (130 for SIGINT); a failure while taking samples with 1.
    """
    parser = argparse.ArgumentParser(
        prog=program_name(argv),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Predict, live, how a started movement continues, with a library of ProMPs "
                    "(Oikonomou et al., ICDL 2024).",
        epilog=usage() + "\n\nExample: predictor_node --ros-args --params-file config/predictor.yaml "
                         f"-r {INPUT_TOPIC}:=/joint_states")
    parser.add_argument("--write-params", metavar="FILE",
                        help="write a --params-file YAML of every parameter at its default to FILE and exit")
    try:
        return _start_and_spin(parser, argv, guard)
    except StartUpInterrupted as interrupted:
        return report(parser.prog, interrupted)


def _start_and_spin(parser: argparse.ArgumentParser, argv, guard: SignalGuard) -> int:
    try:
        options = parser.parse_args(remove_ros_args(argv)[1:])
    except ROS_ARGUMENT_ERRORS as error:
        return _start_up_error(parser.prog, re.sub(r", at /\S+:\d+", "", str(error)))   # rcl's source locations
    if options.write_params:
        try:
            write_params_file(options.write_params)
        except OSError as error:
            return _start_up_error(parser.prog, f"{options.write_params}: {error.strerror or error}")
        return 0
    node = None
    try:
        # rclpy's signal handlers only once the node runs: until then the guard's end the start-up.
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        executor = SingleThreadedExecutor()
        node = PredictorNode(ready=guard.running)     # from its "up" line on, a signal stops it cleanly
        executor.add_node(node)
        freeze_start_up_objects()
        install_signal_handlers(SignalHandlerOptions.ALL)
        if not guard.stop_requested:
            executor.spin_until_future_complete(node.input_failure)
        if node.input_failure.done():
            return 1
    except ExternalShutdownException:              # rclpy's signal handler shut the context down
        pass
    except (LibraryFormatError, ValueError, ParameterException, *ROS_ARGUMENT_ERRORS) as error:
        return _start_up_error(parser.prog, error)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _start_up_error(prog: str, error) -> int:
    """Print a start-up error as one line; return status 2."""
    text = " ".join(str(error).split())
    print(f"{prog}: error: {text}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
