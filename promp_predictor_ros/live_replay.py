"""Live replay: a bag published over ROS to a running predictor node, and what the node publishes recorded.

The ROS side of the bag tools; everything else (reading, writing, splitting,
the offline replay) is in :mod:`promp_predictor_ros.bagtools`, which does not
need rclpy. ``promp-predictor replay --live`` runs :func:`replay_live`.
"""

from __future__ import annotations

import importlib
import threading
import time
from functools import partial
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from .bagtools import (
    MARKER_START,
    NODE_NAMESPACE,
    PREDICTION_TOPICS,
    STRING,
    BagError,
    BagWriter,
    ReplayResult,
    check_topics,
    raw_messages,
)


def _ros_message_class(msgtype: str):
    package, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class _Recorder:
    """Subscribes to the node's prediction topics and keeps what arrives, as ``ros2 bag record`` does."""

    def __init__(self, ros_node, node: str):
        self.received = []                 # (log_time, topic, msgtype, rawdata)
        self._lock = threading.Lock()
        self.subscriptions = []
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for name, msgtype in PREDICTION_TOPICS.items():
            topic = f"{node}/{name}"
            self.subscriptions.append(ros_node.create_subscription(
                _ros_message_class(msgtype), topic, self._callback(topic, msgtype), reliable, raw=True))

    def _callback(self, topic: str, msgtype: str):
        def keep(rawdata: bytes) -> None:
            with self._lock:
                self.received.append((time.time_ns(), topic, msgtype, rawdata))
        return keep

    def count(self) -> int:
        with self._lock:
            return len(self.received)


class _ReceivedCount:
    """The node's count of samples received, from its ``/diagnostics`` (about once a second)."""

    def __init__(self, ros_node, node: str):
        self.value = None
        self._node = node
        ros_node.create_subscription(DiagnosticArray, "/diagnostics", self._update, 10)

    def _update(self, array) -> None:
        for status in array.status:
            if status.hardware_id == self._node:
                self.value = next((int(item.value) for item in status.values if item.key == "received"), self.value)


def _reached(count: _ReceivedCount, target: int) -> bool:
    return count.value >= target


def _wait(condition, timeout: float, period: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(period)
    return True


def _not_found(node: str, topic: str, timeout: float, domain_id: int, subscribed: bool, publishing: bool) -> str:
    """Why the replay found no node to replay into, and what to do about it."""
    if publishing and not subscribed:
        return (f"'{node}' publishes predictions but nothing subscribed to '{topic}' within {timeout:g} s: the node "
                f"listens on its 'observations', so start it with -r observations:={topic}")
    if publishing:
        return f"'{node}' publishes predictions but its ~/reset service did not appear within {timeout:g} s"
    return (f"no node '{node}' subscribed to '{topic}' and publishing predictions within {timeout:g} s (is "
            f"predictor_node running, with -r observations:={topic}, in ROS_DOMAIN_ID {domain_id}?)")


def replay_live(bag, out, topic: str | None = None, marker_topic: str | None = None, node: str = NODE_NAMESPACE,
                rate: float = 1.0, overwrite: bool = False, discovery_timeout: float = 30.0,
                settle_time: float = 1.0, start_delay: float = 0.5, sync_resets: bool = True,
                domain_id: int | None = None) -> ReplayResult:
    """Publish a bag's observations over ROS at their recorded timing and record what a running node publishes.

    Observations go out on their bag topic (remap the node's ``observations``
    to it) with a reliable publisher, as ``ros2 bag play`` does. At a
    ``start:`` marker the node's ``~/reset`` is called and answered before the
    next observation goes out. The node's prediction topics are recorded as
    they arrive (raw CDR, log time = receive time) together with the
    published input and markers.

    Samples and the reset reach the node through different queues: a node
    that lags behind could take samples sent before the marker after the
    reset. With ``sync_resets`` the replay therefore pauses at each ``start:``
    marker until the node's ``/diagnostics`` report that it has received every
    sample sent so far (up to its diagnostics period, about 1 s), then resets
    it and goes on; the pause shifts the log times, not the header stamps the
    node predicts from.

    Parameters
    ----------
    bag, out : path
    topic, marker_topic : str, optional
        As for :func:`~promp_predictor_ros.bagtools.replay_offline`.
    node : str
        Fully qualified name of the running predictor node.
    rate : float
        Speed-up of the recorded timing (2 plays twice as fast).
    overwrite : bool
        Replace ``out`` if it is a bag.
    discovery_timeout : float
        Seconds to wait for the node's subscription, publishers and reset service
        (a node's first start after an install compiles its kernel, about 40 s).
    settle_time : float
        After the last observation, recording stops once nothing has arrived for this long.
    start_delay : float
        Seconds between discovering the node and the first message. Discovery is
        not symmetric: this side can see the node's subscription before the node
        has matched this publisher, and a best-effort subscription loses what
        arrives before (``ros2 bag play --delay`` serves the same purpose).
    sync_resets : bool
        Pause at each ``start:`` marker until the node has every sample sent (see above).
    domain_id : int, optional
        ROS domain (default: ``ROS_DOMAIN_ID``).

    Returns
    -------
    ReplayResult
        ``counts`` and ``drops`` are empty: they are the node's (see its /diagnostics).
    """
    if not rate > 0:
        raise BagError(f"rate must be > 0, got {rate}")
    topic, msgtype = check_topics(bag, topic, marker_topic)
    writer = BagWriter(out, overwrite=overwrite)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    ros_node = rclpy.create_node("promp_bag_replay", context=context, start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(ros_node)
    stop = threading.Event()

    def spin():
        while not stop.is_set() and context.ok():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin, name="promp_bag_replay", daemon=True)
    try:
        recorder = _Recorder(ros_node, node)
        publisher = ros_node.create_publisher(_ros_message_class(msgtype), topic,
                                              QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        markers = reset = received = None
        if marker_topic is not None:
            markers = ros_node.create_publisher(_ros_message_class(STRING), marker_topic, 10)
            reset = ros_node.create_client(Trigger, f"{node}/reset")
            if sync_resets:
                received = _ReceivedCount(ros_node, node)
        spinner.start()
        ready = _wait(lambda: publisher.get_subscription_count() > 0
                      and recorder.subscriptions[0].get_publisher_count() > 0
                      and (reset is None or reset.service_is_ready()), discovery_timeout)
        if not ready:
            raise BagError(_not_found(node, topic, discovery_timeout, context.get_domain_id(),
                                      publisher.get_subscription_count() > 0,
                                      recorder.subscriptions[0].get_publisher_count() > 0))
        time.sleep(start_delay)
        if received is not None and not _wait(lambda: received.value is not None, discovery_timeout):
            raise BagError(f"no /diagnostics from '{node}' within {discovery_timeout:g} s to synchronize the "
                           "resets with")
        already = received.value if received is not None else 0
        published = []                     # (log_time, topic, msgtype, rawdata) of what went out
        samples, first_log_time, start = 0, None, time.monotonic()
        for connection, log_time, rawdata, message in raw_messages(bag, [t for t in (topic, marker_topic) if t]):
            first_log_time = log_time if first_log_time is None else first_log_time
            delay = start + (log_time - first_log_time) * 1e-9 / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if connection.topic == topic:
                publisher.publish(bytes(rawdata))
                samples += 1
            else:
                markers.publish(bytes(rawdata))
                if message.data.strip().startswith(MARKER_START):
                    paused = time.monotonic()
                    if received is not None and not _wait(partial(_reached, received, already + samples),
                                                          discovery_timeout):
                        raise BagError(f"'{node}' reported {received.value - already} of the {samples} samples "
                                       f"sent within {discovery_timeout:g} s; is it dropping input?")
                    start += time.monotonic() - paused
                    future = reset.call_async(Trigger.Request())
                    if not _wait(future.done, discovery_timeout, 0.001):
                        raise BagError(f"'{node}/reset' did not answer within {discovery_timeout:g} s")
            published.append((time.time_ns(), connection.topic, connection.msgtype, rawdata))
        last = (-1, time.monotonic())

        def settled():
            nonlocal last
            count = recorder.count()
            if count != last[0]:
                last = (count, time.monotonic())
            return time.monotonic() - last[1] >= settle_time

        _wait(settled, 60.0 + settle_time, 0.05)
    finally:
        stop.set()
        if spinner.is_alive():
            spinner.join()
        executor.shutdown()
        ros_node.destroy_node()
        rclpy.try_shutdown(context=context)
    with writer:
        for log_time, name, type_name, rawdata in sorted(published + recorder.received, key=lambda r: r[0]):
            writer.write_raw(name, type_name, rawdata, log_time)
    return ReplayResult(Path(out), topic, samples, dict(writer.counts), {}, {})
