#!/usr/bin/env python3
"""What taking and publishing messages costs a Python node at 1 kHz, apart from any work on them.

Two measurements, each against a separate publisher or subscriber process over DDS on this machine:

1. receiving: 7-joint JointStates at 1 kHz for ``--seconds``, taken by rclpy's SingleThreadedExecutor
   (a subscription with a trivial callback) or by a :class:`SubscriptionThread`; this process's CPU
   time (every thread, DDS's included) per message received;
2. publishing: the node's ``~/mean`` (a 100 x 7 Float64MultiArray) to a reliable subscriber in
   another process; wall time per ``publish`` call.

Run: ``.venv/bin/python scripts/subscription_overhead.py [--seconds 10] [--domain-id 150]`` (about 40 s).
"""

import argparse
import multiprocessing
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from promp_predictor_ros.bench.node_harness import publish_joint_states
from promp_predictor_ros.messages import multi_array
from promp_predictor_ros.node import INPUT_QOS
from promp_predictor_ros.node_interface import INPUT_TOPIC
from promp_predictor_ros.subscription_thread import SubscriptionThread

RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def receive(domain_id: int, seconds: float, threaded: bool) -> tuple[int, float]:
    """Messages received and CPU µs per message, taken by the executor or by a SubscriptionThread."""
    spawn = multiprocessing.get_context("spawn")
    connection, publisher_end = spawn.Pipe()
    values = np.sin(np.outer(np.linspace(0.0, 1.0, 1000), np.arange(1, 8)))
    publisher = spawn.Process(target=publish_joint_states, args=(domain_id, values, 1000.0, seconds, publisher_end))
    publisher.start()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("overhead_subscriber", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    received = []
    if threaded:
        taker = SubscriptionThread(node, JointState, f"/{INPUT_TOPIC}", received.append, INPUT_QOS)
    else:
        node.create_subscription(JointState, f"/{INPUT_TOPIC}", received.append, INPUT_QOS)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        connection.recv()                                     # "ready"
        while node.count_publishers(f"/{INPUT_TOPIC}") == 0:
            time.sleep(0.05)
        time.sleep(1.0)
        received.clear()
        cpu_begin = time.process_time()
        connection.send("go")
        connection.recv()                                     # the stamps: the publisher is done
        time.sleep(0.2)
        cpu = time.process_time() - cpu_begin
        count = len(received)
    finally:
        publisher.join(timeout=10)
        if threaded:
            taker.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        spinner.join(timeout=5)
    return count, cpu / max(count, 1) * 1e6


def _subscribe(domain_id: int, seconds: float, connection) -> None:
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("overhead_receiver", context=context)
    node.create_subscription(Float64MultiArray, "/overhead/mean", lambda _: None, RELIABLE)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    connection.send("ready")
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def publish_cost(domain_id: int, count: int = 3000) -> tuple[float, float]:
    """Median and p99 µs of one publish of a (100, 7) Float64MultiArray to a reliable subscriber elsewhere."""
    spawn = multiprocessing.get_context("spawn")
    connection, subscriber_end = spawn.Pipe()
    subscriber = spawn.Process(target=_subscribe, args=(domain_id, count / 1000.0 + 15.0, subscriber_end))
    subscriber.start()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("overhead_publisher", context=context)
    publisher = node.create_publisher(Float64MultiArray, "/overhead/mean", 10)
    message = multi_array(np.zeros((100, 7)), ("time", "dof"))
    try:
        connection.recv()
        while publisher.get_subscription_count() == 0:
            time.sleep(0.05)
        time.sleep(1.0)
        costs = []
        for _ in range(count):
            begin = time.perf_counter()
            publisher.publish(message)
            costs.append(time.perf_counter() - begin)
            time.sleep(0.001)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        subscriber.join(timeout=30)
    costs = np.array(costs) * 1e6
    return float(np.median(costs)), float(np.percentile(costs, 99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="seconds of 1 kHz input per receiver")
    parser.add_argument("--domain-id", type=int, default=150, help="ROS domain of the run")
    args = parser.parse_args()
    for threaded, label in ((False, "SingleThreadedExecutor"), (True, "SubscriptionThread")):
        count, cpu = receive(args.domain_id, args.seconds, threaded)
        print(f"receive, {label:<22}: {count} of {int(args.seconds * 1000)} messages, {cpu:.0f} µs CPU per message")
    median, p99 = publish_cost(args.domain_id)
    print(f"publish a (100, 7) Float64MultiArray to a reliable subscriber in another process: "
          f"median {median:.0f} µs, p99 {p99:.0f} µs")


if __name__ == "__main__":
    main()
