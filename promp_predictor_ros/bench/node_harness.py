"""The three-process node harness: a publisher process, the node as a subprocess, and a probe in this one.

Nothing imports rclpy before a function here runs, so the rest of the bench
works without ROS.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from ..node_interface import DIAGNOSTICS_TOPIC, INPUT_TOPIC, NODE_NAME, prediction_topic
from ..session import StartMode
from .core_timing import latency_stats
from .settings import SAMPLE_RATE


def default_domain_id() -> int:
    """A ROS domain for the node run, 101..200, derived from the process id (tests use 1..100)."""
    return 101 + os.getpid() % 100


def paced_ticks(rate: float, seconds: float):
    """Yield 0, 1, ... one tick every 1 / ``rate`` s for ``seconds``, each at its scheduled time (no drift)."""
    period = 1.0 / rate
    start = time.perf_counter()
    for i in range(int(round(seconds * rate))):
        delay = start + i * period - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        yield i


def publish_joint_states(domain_id: int, values, rate: float, seconds: float, connection) -> None:
    """Send the rows of ``values`` (cycled) as 7-joint JointStates at ``rate`` Hz (run in a process of its own).

    Waits until the node subscribes, sends, then sends the stamps (ns) of what
    it published through ``connection``. Its own process: in the measuring
    process its wake-ups would wait for the GIL behind the receipts.
    """
    import rclpy
    from builtin_interfaces.msg import Time
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("promp_predictor_bench_publisher", context=context)
    try:
        publisher = node.create_publisher(JointState, f"/{INPUT_TOPIC}", qos_profile_sensor_data)
        connection.send("ready")
        if connection.recv() != "go":
            return
        message = JointState(name=[f"joint{i + 1}" for i in range(values.shape[1])])
        stamps = []
        for i in paced_ticks(rate, seconds):
            now = time.time_ns()
            message.header.stamp = Time(sec=now // 1_000_000_000, nanosec=now % 1_000_000_000)
            message.position = values[i % len(values)].tolist()
            publisher.publish(message)
            stamps.append(now)
        connection.send(stamps)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


class _NodeProbe:
    """Records what the node sends back: ~/mean receipts (a thread of their own), ~/trajectory and /diagnostics."""

    def __init__(self, context, node_name: str):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray
        from trajectory_msgs.msg import JointTrajectory

        from ..subscription_thread import SubscriptionThread

        self.node = Node("promp_predictor_bench", context=context)
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.mean_topic = prediction_topic("mean", f"/{node_name}")
        self.mean_receipts = []
        self.trajectory_latencies = []
        self.periods = []
        self.diagnostics = None
        # Raw: the receipt time is all that is kept of ~/mean.
        self.mean_thread = SubscriptionThread(self.node, Float64MultiArray, self.mean_topic,
                                              lambda _: self.mean_receipts.append(time.time_ns()), reliable,
                                              raw=True)
        self.node.create_subscription(JointTrajectory, prediction_topic("trajectory", f"/{node_name}"),
                                      self._on_trajectory, reliable)
        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, reliable)
        self.node_name = node_name

    def _on_trajectory(self, message) -> None:
        stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
        self.trajectory_latencies.append(time.time_ns() - stamp)

    def _on_diagnostics(self, message) -> None:
        for status in message.status:
            if status.hardware_id.endswith(self.node_name):
                self.diagnostics = {pair.key: pair.value for pair in status.values}
                if self.diagnostics.get("stamp_to_publish_p99_ms", "n/a") != "n/a":
                    self.periods.append({key: float(self.diagnostics[key]) for key in PERIOD_KEYS})

    def connected(self) -> bool:
        return (self.node.count_subscribers(f"/{INPUT_TOPIC}") > 0
                and self.node.count_publishers(self.mean_topic) > 0)

    def close(self) -> None:
        self.mean_thread.stop()
        self.node.destroy_node()


#: What the bench keeps of each /diagnostics period of the node.
PERIOD_KEYS = ("stamp_to_publish_median_ms", "stamp_to_publish_p99_ms", "stamp_to_publish_max_ms",
               "update_latency_median_ms", "update_latency_max_ms")


def measure_node(library_path: Path, values: np.ndarray, seconds: float, domain_id: int,
                 blas_threads: int = 0, rate: float = SAMPLE_RATE, start_timeout: float = 60.0) -> dict:
    """Run the node as a subprocess and feed it JointStates at ``rate`` Hz for ``seconds`` from another one.

    Three processes: the node (``start_mode:=first_sample``, so one movement
    follows the other for as long as samples come), the publisher
    (:func:`publish_joint_states`) and this one, which records the node's
    /diagnostics, its ``~/mean`` (through a :class:`SubscriptionThread`) and
    ``~/trajectory``. The node measures stamp-to-publish itself, on the clock
    that stamped the samples, and reports median, p99 and max per second in
    /diagnostics. ``~/mean`` has no header: the i-th received is taken as the
    prediction of the i-th sample sent, exact when every sample was processed
    and every prediction received (``order_matched``); it adds the delivery to
    this process. The stamped ``~/trajectory`` (at ``display_rate``) gives exact
    stamp-to-receipt latencies of a subset. ``blas_threads`` > 0 sets
    ``OPENBLAS_NUM_THREADS`` of the node.

    Returns
    -------
    dict
        ``sent``, ``processed`` and ``received_by_node`` (from the node's last
        /diagnostics), ``dropped`` (sent - processed), ``stamp_to_publish``
        (the node's own: median of the per-second medians, worst per-second
        p99, max, in ms), ``predictions_received``, ``latency_mean`` and
        ``latency_trajectory`` (stamp to receipt here, median/p99 in µs; the
        first an upper bound when not ``order_matched``), and the median of the
        node's per-second ``update_latency_median_ms`` (its callback time).
    """
    import multiprocessing

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from ..node import interrupt

    environment = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    if blas_threads:
        environment["OPENBLAS_NUM_THREADS"] = str(blas_threads)
    log = tempfile.NamedTemporaryFile("w+", prefix="promp_bench_node_", suffix=".log", delete=False)
    process = subprocess.Popen(
        [sys.executable, "-m", "promp_predictor_ros.node", "--ros-args",
         "-p", f"library_path:={library_path}", "-p", f"start_mode:={StartMode.FIRST_SAMPLE}"],
        env=environment, stdout=log, stderr=subprocess.STDOUT)
    connection, publisher_end = multiprocessing.get_context("spawn").Pipe()
    publisher = multiprocessing.get_context("spawn").Process(
        target=publish_joint_states, args=(domain_id, values, rate, seconds, publisher_end), daemon=True)
    publisher.start()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    executor = SingleThreadedExecutor(context=context)
    probe = _NodeProbe(context, NODE_NAME)
    executor.add_node(probe.node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        deadline = time.monotonic() + start_timeout
        while not (probe.connected() and connection.poll()):
            if process.poll() is not None or not publisher.is_alive() or time.monotonic() > deadline:
                raise RuntimeError(f"the node or the publisher did not come up (see {log.name}): {_tail(log.name)}")
            time.sleep(0.1)
        connection.recv()                                # "ready"
        time.sleep(1.0)                                  # let discovery settle every way
        probe.mean_receipts.clear()
        probe.trajectory_latencies.clear()
        probe.periods.clear()
        cpu_begin, wall_begin = process_cpu_seconds(process.pid), time.monotonic()
        connection.send("go")
        if not connection.poll(seconds + start_timeout):
            raise RuntimeError("the publisher did not finish")
        stamps = connection.recv()
        cpu_end, wall_end = process_cpu_seconds(process.pid), time.monotonic()
        sent = len(stamps)
        settle = time.monotonic() + 5.0
        while time.monotonic() < settle:                 # the last predictions, and a fresh /diagnostics
            counts = probe.diagnostics or {}
            if len(probe.mean_receipts) >= sent and int(counts.get("received", -1)) >= sent:
                break
            time.sleep(0.1)
        time.sleep(1.5)
        counts = dict(probe.diagnostics or {})
    finally:
        publisher.join(timeout=10)
        if publisher.is_alive():
            publisher.kill()
        executor.shutdown()
        probe.close()
        rclpy.try_shutdown(context=context)
        spinner.join(timeout=5)
        interrupt(process, timeout=10)
        log.close()
    receipts = np.array(probe.mean_receipts, dtype=np.int64)
    processed = int(counts["processed"]) if "processed" in counts else None
    order_matched = processed == sent and len(receipts) == sent
    matched = min(len(receipts), sent)
    periods = probe.periods
    report = {
        "rate_hz": rate, "seconds": seconds, "sent": sent,
        "received_by_node": int(counts["received"]) if "received" in counts else None,
        "processed": processed,
        "dropped": None if processed is None else sent - processed,
        "node_drop_counts": {key: int(value) for key, value in counts.items() if key.startswith("dropped_")},
        "kernel": counts.get("kernel"),
        "node_cpu_percent": (100.0 * (cpu_end - cpu_begin) / (wall_end - wall_begin)
                             if cpu_begin is not None and cpu_end is not None else None),
        "stamp_to_publish": {
            "periods": len(periods),
            "median_ms": float(np.median([p["stamp_to_publish_median_ms"] for p in periods])) if periods else None,
            "worst_p99_ms": max(p["stamp_to_publish_p99_ms"] for p in periods) if periods else None,
            "max_ms": max(p["stamp_to_publish_max_ms"] for p in periods) if periods else None,
            "p99_ms_per_period": [p["stamp_to_publish_p99_ms"] for p in periods],
            "max_ms_per_period": [p["stamp_to_publish_max_ms"] for p in periods],
            "callback_max_ms_per_period": [p["update_latency_max_ms"] for p in periods],
        },
        "predictions_received": int(len(receipts)),
        "order_matched": order_matched,
        "latency_mean": latency_stats(receipts[:matched] - np.array(stamps[:matched])) if matched else None,
        "latency_trajectory": latency_stats(probe.trajectory_latencies) if probe.trajectory_latencies else None,
        "node_update_latency_median_ms": (float(np.median([p["update_latency_median_ms"] for p in periods]))
                                          if periods else None),
        "node_log": log.name,
    }
    return report


def process_cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` so far, all its threads (Linux /proc; None elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")      # utime, stime


def _tail(path: str, lines: int = 5) -> str:
    with open(path, encoding="utf-8", errors="replace") as stream:
        return " | ".join(stream.read().splitlines()[-lines:])
