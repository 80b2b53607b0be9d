#!/usr/bin/env python3
"""Soak the promp_predictor node: N minutes at 1 kHz with a share of hostile samples (issue 11). Not a test.

Three processes: the node (``python -m promp_predictor_ros.node_command``, start mode
``first_sample``), a publisher process that sends 7-joint JointStates at ``--rate`` Hz, each
replaced with probability ``--junk`` by one of the hostile classes of ``test/hostile_samples.py``
(NaN/Inf, 1e300, wrong, missing or repeated joints, names and positions of different lengths,
nanosec overflow, stamps far ahead or behind), and this one, which listens to the node's
``~/mean`` and ``/diagnostics`` and reads its RSS from ``/proc``.

Every minute it prints a line; at the end the samples sent and taken, the drops by reason
(against the junk sent of each class), the ~/mean messages received and how many held a
non-finite value (must be 0), and the node's RSS after the warm-up and at the end (must stay
within 5 MB). Exit status 0 when the node lived through, no mean was non-finite and the RSS
stayed flat; else 1.

Run: ``.venv/bin/python scripts/soak.py [--minutes 10] [--rate 1000] [--junk 0.02] [--domain-id 150]``.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "test"))                     # the hostile sample classes live beside the tests

from hostile_samples import HOSTILE_CLASSES, good_sample  # noqa: E402

from promp_predictor_ros.bench.node_harness import default_domain_id, paced_ticks  # noqa: E402
from promp_predictor_ros.node_interface import (  # noqa: E402
    DIAGNOSTICS_TOPIC,
    FULLY_QUALIFIED_NODE_NAME,
    INPUT_TOPIC,
    prediction_topic,
)

#: Seconds of streaming before the RSS that counts as the start is read (allocations of the first
#: movements, DDS buffers).
WARM_UP = 30.0
RSS_LIMIT_MB = 5.0


def rss_mb(pid: int) -> float | None:
    """Resident set size of process ``pid`` in MB (Linux /proc)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def publish(domain_id: int, rate: float, seconds: float, junk: float, seed: int, connection) -> None:
    """Send good and hostile JointStates at ``rate`` Hz for ``seconds`` (run in a process of its own).

    Waits for the node's subscription and for "go"; then sends, and at the end sends back a Counter of
    the messages sent by class (``good`` and the names of HOSTILE_CLASSES).
    """
    import rclpy
    from sensor_msgs.msg import JointState

    from promp_predictor_ros.node import INPUT_QOS

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("promp_predictor_soak_publisher", context=context)
    try:
        publisher = node.create_publisher(JointState, f"/{INPUT_TOPIC}", INPUT_QOS)
        while publisher.get_subscription_count() == 0:
            time.sleep(0.05)
        connection.send("ready")
        if connection.recv() != "go":
            return
        rng = np.random.default_rng(seed)
        names = list(HOSTILE_CLASSES)
        sent = Counter()
        for _ in paced_ticks(rate, seconds):
            stamp = time.time()
            if rng.random() < junk:
                name = names[rng.integers(len(names))]
                message = HOSTILE_CLASSES[name].build(stamp, rng)
            else:
                name, message = "good", good_sample(stamp)
            publisher.publish(message)
            sent[name] += 1
        connection.send(sent)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


class Probe:
    """The node's ~/mean (counted, and checked for non-finite values) and its latest diagnostics."""

    def __init__(self, context):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from std_msgs.msg import Float64MultiArray

        self.node = rclpy.create_node("promp_predictor_soak_probe", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.means = 0
        self.non_finite = 0
        self.status = None
        self.node.create_subscription(Float64MultiArray, prediction_topic("mean"), self._on_mean,
                                      QoSProfile(depth=1000))
        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, 10)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _on_mean(self, message) -> None:
        self.means += 1
        if not np.isfinite(np.asarray(message.data)).all():
            self.non_finite += 1

    def _on_diagnostics(self, array) -> None:
        for status in array.status:
            if status.hardware_id == FULLY_QUALIFIED_NODE_NAME:
                self.status = {kv.key: kv.value for kv in status.values}

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.executor.remove_node(self.node)
        self.node.destroy_node()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=1000.0, help="samples per second")
    parser.add_argument("--junk", type=float, default=0.02, help="share of hostile samples")
    parser.add_argument("--domain-id", type=int, default=default_domain_id())
    parser.add_argument("--library", default=str(ROOT / "config" / "arm_library.npz"))
    parser.add_argument("--seed", type=int, default=1)
    options = parser.parse_args()
    seconds = options.minutes * 60.0

    import rclpy

    from promp_predictor_ros.session import DROP_REASONS

    environment = {**os.environ, "ROS_DOMAIN_ID": str(options.domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                   "PYTHONUNBUFFERED": "1"}
    log = tempfile.NamedTemporaryFile("w", prefix="soak_node_", suffix=".log", delete=False)
    node = subprocess.Popen([sys.executable, "-m", "promp_predictor_ros.node_command", "--ros-args",
                             "-p", f"library_path:={options.library}", "-p", "start_mode:=first_sample"],
                            env=environment, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=options.domain_id)
    probe = Probe(context)
    spawn = multiprocessing.get_context("spawn")
    connection, publisher_end = spawn.Pipe()
    publisher = spawn.Process(target=publish, args=(options.domain_id, options.rate, seconds, options.junk,
                                                    options.seed, publisher_end))
    publisher.start()
    try:
        if not connection.poll(120.0) or connection.recv() != "ready":
            raise SystemExit(f"soak: the node did not subscribe within 120 s (log {log.name})")
        while probe.status is None:
            time.sleep(0.1)
        rss_before = rss_mb(node.pid)
        connection.send("go")
        start = time.monotonic()
        rss_start = None
        print(f"soak: {options.minutes:g} min at {options.rate:g} Hz, {options.junk:.0%} junk, domain "
              f"{options.domain_id}, node pid {node.pid} (log {log.name}); RSS {rss_before:.1f} MB before samples")
        next_report = 60.0
        while time.monotonic() - start < seconds:
            time.sleep(1.0)
            elapsed = time.monotonic() - start
            if node.poll() is not None:
                break
            if rss_start is None and elapsed >= WARM_UP:
                rss_start = rss_mb(node.pid)
            if elapsed >= next_report:
                next_report += 60.0
                status = probe.status or {}
                drops = sum(int(status.get(f"dropped_{reason}", 0)) for reason in DROP_REASONS)
                print(f"  {elapsed / 60:5.1f} min: node received {status.get('received')}, dropped {drops}, "
                      f"means {probe.means} ({probe.non_finite} non-finite), RSS {rss_mb(node.pid):.1f} MB, "
                      f"input {status.get('input_rate_hz')} Hz, update median {status.get('update_latency_median_ms')}"
                      f" ms", flush=True)
        alive = node.poll() is None
        sent = connection.recv() if alive and connection.poll(30.0) else Counter()
        time.sleep(2.5)                                      # the last diagnostics after the last sample
        rss_end = rss_mb(node.pid) if alive else None
        status = probe.status or {}
    finally:
        publisher.join(timeout=30.0)
        if publisher.is_alive():
            publisher.kill()
        probe.close()
        rclpy.try_shutdown(context=context)
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
        try:
            node.wait(timeout=30.0)
        except subprocess.TimeoutExpired:
            node.kill()
            node.wait()
        log.close()

    total = sum(sent.values())
    print(f"samples: sent {total} ({sent['good']} good, {total - sent['good']} junk), taken by the node "
          f"{status.get('received')}, processed {status.get('processed')}, published {status.get('published')}, "
          f"movements {status.get('movements')}")
    print("drops by reason (node) against junk sent by class:")
    for reason in DROP_REASONS:
        classes = [name for name, hostile in HOSTILE_CLASSES.items() if reason in hostile.reasons]
        print(f"  {reason:<22}{status.get(f'dropped_{reason}', '?'):>8}   junk sent: "
              + (", ".join(f"{name} {sent[name]}" for name in classes) or "-"))
    print(f"~/mean received: {probe.means}, non-finite: {probe.non_finite}")
    print(f"node RSS: {rss_before:.1f} MB before samples, {rss_start or float('nan'):.1f} MB after {WARM_UP:g} s, "
          f"{rss_end or float('nan'):.1f} MB at the end")
    growth = (rss_end - rss_start) if rss_end is not None and rss_start is not None else None
    print(f"node: {'alive to the end' if alive else f'DIED (status {node.returncode})'}, exit status after "
          f"SIGINT {node.returncode}; RSS growth {growth if growth is None else f'{growth:+.1f} MB'}; "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}; node log {log.name}")
    ok = alive and probe.non_finite == 0 and growth is not None and abs(growth) <= RSS_LIMIT_MB
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
