"""The promp_predictor node as a process of its own, as ``ros2 run`` starts it (issue 11).

Every start-up error and a SIGINT or SIGTERM while starting end it with status 2 (130 for
SIGINT) and one line, never a traceback; an independent rclpy publisher's hostile JointStates
never end it, each is counted under its drop reason, and good samples after them are still
predicted. Each process runs in this test run's ROS domain with localhost discovery.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ros_domain_id
from diagnostic_msgs.msg import DiagnosticArray
from hostile_samples import HOSTILE_CLASSES, good_sample
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from promp_predictor_ros.node import INPUT_QOS
from promp_predictor_ros.node_interface import (
    DIAGNOSTICS_TOPIC,
    FULLY_QUALIFIED_NODE_NAME,
    INPUT_TOPIC,
    prediction_topic,
)
from promp_predictor_ros.session import DROP_REASONS

ROOT = Path(__file__).resolve().parent.parent
ARM_LIBRARY = ROOT / "config" / "arm_library.npz"
CONSOLE_SCRIPT = str(Path(sys.executable).parent / "predictor_node")
MODULE = [sys.executable, "-m", "promp_predictor_ros.node_command"]
TIMEOUT = 60.0


def node_environment(**changes) -> dict:
    environment = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain_id()), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                   "PYTHONUNBUFFERED": "1"}
    environment.update(changes)
    return {name: value for name, value in environment.items() if value is not None}


def start_node(command, arguments, **options) -> subprocess.Popen:
    return subprocess.Popen([*command, *arguments], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, **options)


def finish(process: subprocess.Popen, timeout: float = TIMEOUT) -> str:
    """Wait for the process to end (kill it if it does not) and return its output."""
    try:
        output, _ = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        output, _ = process.communicate()
        raise AssertionError(f"the node did not end within {timeout} s: {output[-2000:]}") from None
    return output


# -------------------------------------------------------------------- start-up
def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


START_UP_ERRORS = {
    # name: (arguments given the tmp_path, what the line says)
    "default library, another folder, no AMENT_PREFIX_PATH": (
        lambda tmp: [], "config/arm_library.npz: no such file in the working directory"),
    "missing library": (lambda tmp: ["--ros-args", "-p", f"library_path:={tmp / 'none.npz'}"],
                        "none.npz: no such file"),
    "not a library": (lambda tmp: ["--ros-args", "-p",
                                   f"library_path:={_write(tmp / 'bad.yaml', 'primitives: [1, 2')}"], "bad.yaml"),
    "missing params file": (lambda tmp: ["--ros-args", "--params-file", str(tmp / "none.yaml")],
                            "Couldn't parse params file"),
    "malformed params file": (lambda tmp: ["--ros-args", "--params-file", str(_write(
        tmp / "params.yaml", "promp_predictor:\n  ros__parameters:\n    horizon: [1, {a: 2}\n"))],
        "Couldn't parse params file"),
    "params file of the wrong shape": (lambda tmp: ["--ros-args", "--params-file", str(_write(
        tmp / "params.yaml", "promp_predictor: 3\n"))], "Cannot have a value before ros__parameters"),
    "parameter of the wrong type": (lambda tmp: ["--ros-args", "-p", f"library_path:={ARM_LIBRARY}",
                                                 "-p", "horizon:=many"], "horizon"),
    "parameter out of range": (lambda tmp: ["--ros-args", "-p", f"library_path:={ARM_LIBRARY}",
                                            "-p", "max_stamp_jump:=0.0"], "max_stamp_jump"),
    "malformed -p": (lambda tmp: ["--ros-args", "-p", "horizon"], "Couldn't parse parameter override rule"),
}


@pytest.mark.parametrize("case", sorted(START_UP_ERRORS))
def test_a_start_up_error_ends_the_node_with_status_2_and_one_line(tmp_path, case):
    arguments, expected = START_UP_ERRORS[case]
    folder = tmp_path / "elsewhere"
    folder.mkdir()
    process = start_node([CONSOLE_SCRIPT], arguments(tmp_path), cwd=folder,
                         env=node_environment(AMENT_PREFIX_PATH=None))
    lines = finish(process).strip().splitlines()
    assert process.returncode == 2, lines
    assert len(lines) == 1 and lines[0].startswith("predictor_node: error: ") and expected in lines[0], lines


def _handles(pid: int, signum: int) -> bool:
    """Whether the process has a handler of its own for ``signum`` (its SigCgt mask in /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (signum - 1) & 1)
    return False


@pytest.mark.parametrize("signum, status, command", [
    (signal.SIGINT, 130, [CONSOLE_SCRIPT]),
    (signal.SIGTERM, 2, MODULE),
])
def test_a_signal_while_starting_ends_the_node_with_one_line(signum, status, command):
    process = start_node(command, ["--ros-args", "-p", f"library_path:={ARM_LIBRARY}"], env=node_environment())
    deadline = time.monotonic() + TIMEOUT
    # Python itself catches SIGINT from its start; SIGTERM is caught once the start-up guard is installed,
    # before the node's imports (a second or more).
    while not _handles(process.pid, signal.SIGTERM):
        assert process.poll() is None and time.monotonic() < deadline
        time.sleep(0.001)
    process.send_signal(signum)
    lines = finish(process).strip().splitlines()
    assert process.returncode == status, lines
    name = signal.Signals(signum).name
    assert lines == [f"predictor_node: stopped by {name} while starting; the node did not start"]


def test_sigterm_stops_a_running_node_cleanly():
    process = start_node(MODULE, ["--ros-args", "-p", f"library_path:={ARM_LIBRARY}"], env=node_environment())
    try:
        started = process.stdout.readline()
        assert "3 primitives" in started, started
        process.send_signal(signal.SIGTERM)
        output = finish(process)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 0 and "Traceback" not in output and "error" not in output


def test_a_renamed_namespaced_node_takes_the_params_file_and_names_a_misspelled_parameter(tmp_path):
    """The shipped params file is keyed /**; integers are taken for floating-point parameters."""
    params = tmp_path / "params.yaml"
    params.write_text((ROOT / "config" / "predictor.yaml").read_text().replace('method: "library"',
                                                                              'method: "baseline"')
                      + "    band_sigmaa: 3\n")
    process = start_node(MODULE, ["--ros-args", "--params-file", str(params), "-p", f"library_path:={ARM_LIBRARY}",
                                  "-p", "band_sigma:=3", "-r", "__node:=left_arm_predictor", "-r", "__ns:=/left"],
                         env=node_environment())
    try:
        output = ""
        deadline = time.monotonic() + TIMEOUT
        while "3 primitives" not in output and time.monotonic() < deadline:
            output += process.stdout.readline()
        process.send_signal(signal.SIGINT)
        output += finish(process)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 0, output
    assert "[left.left_arm_predictor]" in output and "method baseline" in output
    assert "parameter 'band_sigmaa' is not a parameter of this node (did you mean 'band_sigma'?)" in output
    assert "Traceback" not in output


# ------------------------------------------------------------- hostile samples
class Peer:
    """An rclpy node of the test process that feeds the node process and listens to its mean and diagnostics."""

    def __init__(self, context):
        self.node = Node("hostile_publisher", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.publisher = self.node.create_publisher(JointState, INPUT_TOPIC, INPUT_QOS)
        self.means = []
        self.node.create_subscription(Float64MultiArray, prediction_topic("mean"), self.means.append,
                                      QoSProfile(depth=10000))
        self.status = None
        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diagnostics, 10)

    def _on_diagnostics(self, array):
        for status in array.status:
            if status.hardware_id == FULLY_QUALIFIED_NODE_NAME:
                self.status = {kv.key: kv.value for kv in status.values}

    def spin_until(self, condition, timeout=TIMEOUT):
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, "timed out waiting for the node"
            self.executor.spin_once(timeout_sec=0.01)

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def send(self, message):
        self.publisher.publish(message)
        self.executor.spin_once(timeout_sec=0.001)            # paced: best-effort samples are not lost

    def close(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()


def test_hostile_samples_from_another_process_never_end_the_node(ros_context):
    process = start_node(MODULE, ["--ros-args", "-p", f"library_path:={ARM_LIBRARY}", "-p", "start_mode:=first_sample"],
                         env=node_environment())
    peer = Peer(ros_context)
    try:
        peer.spin_until(lambda: peer.publisher.get_subscription_count() > 0 and peer.status is not None
                        and peer.node.count_publishers(prediction_topic("mean")) > 0)
        # Matched on the publisher's side is not yet on the node's: send until the node has taken samples, then
        # take its counts once none is under way.
        stamp = 1000.0
        while int(peer.status["received"]) == 0:
            stamp += 0.001
            peer.send(good_sample(stamp))
            peer.spin_for(0.05)
        peer.status = None
        peer.spin_until(lambda: peer.status is not None)
        baseline = {key: int(peer.status[key]) for key in ("received", "published")}
        assert sum(int(peer.status[f"dropped_{reason}"]) for reason in DROP_REASONS) == 0
        peer.means.clear()
        rng = np.random.default_rng(11)
        sent, expected = baseline["received"], {}
        for _ in range(3):
            stamp += 4.0                                      # past 1 + overrun: the movement ends (logged as info)
            for hostile in HOSTILE_CLASSES.values():
                for _ in range(3):                            # good samples between, so the stream goes on
                    stamp += 0.001
                    peer.send(good_sample(stamp))
                stamp += 0.001
                peer.send(hostile.build(stamp, rng))
                expected[hostile.reasons] = expected.get(hostile.reasons, 0) + 1
                sent += 4
        for _ in range(20):
            stamp += 0.001
            peer.send(good_sample(stamp))
        sent += 20
        peer.spin_until(lambda: int(peer.status["received"]) == sent)
        status = peer.status
        for reasons, count in expected.items():
            assert sum(int(status[f"dropped_{reason}"]) for reason in reasons) == count, (reasons, status)
        assert sum(int(status[f"dropped_{reason}"]) for reason in DROP_REASONS) == sum(expected.values())
        published = int(status["published"])
        assert published == sent - sum(expected.values())
        peer.spin_until(lambda: len(peer.means) == published - baseline["published"])

        # A burst far beyond the input queue: some are lost, none ends the node; then good samples are predicted.
        for _ in range(5 * INPUT_QOS.depth):
            stamp += 0.0001
            peer.publisher.publish(good_sample(stamp))
        time.sleep(1.0)
        before = len(peer.means)
        for _ in range(20):
            stamp += 0.001
            peer.send(good_sample(stamp))
        peer.spin_until(lambda: len(peer.means) >= before + 20)
        assert all(np.isfinite(message.data).all() for message in peer.means)
        assert process.poll() is None, finish(process)
    finally:
        peer.close()
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    output = finish(process)
    assert process.returncode == 0, output[-2000:]
    assert "Traceback" not in output and "FATAL" not in output, output[-3000:]


# ------------------------------------------------------------------------ BLAS
#: After predictor_node's main has imported the node (numpy), the largest thread count of a BLAS library.
_BLAS_THREADS_AFTER_MAIN = """
import contextlib, io
from threadpoolctl import threadpool_info
from promp_predictor_ros.node_command import main
with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
    main(["predictor_node", "--help"])
print(max(info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"))
"""


@pytest.mark.parametrize("given, threads", [(None, 1), ("2", 2)])
def test_the_node_command_runs_blas_single_threaded_unless_told_otherwise(given, threads):
    """OpenBLAS's default, a thread per core, made a baseline rebuild 130 times slower on a loaded 2-core machine
    (130 s, 1 s with one thread); OPENBLAS_NUM_THREADS given is kept."""
    unset = dict.fromkeys(("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"))
    result = subprocess.run([sys.executable, "-c", _BLAS_THREADS_AFTER_MAIN], capture_output=True, text=True,
                            env=node_environment(**{**unset, "OPENBLAS_NUM_THREADS": given}), timeout=TIMEOUT)
    assert result.returncode == 0, result.stderr
    assert int(result.stdout.split()[-1]) == threads


def test_without_the_limit_blas_would_take_more_than_one_thread():
    """The check above can fail: on this machine OpenBLAS starts more than one thread by default."""
    if (os.cpu_count() or 1) < 2:
        pytest.skip("one core: OpenBLAS starts one thread anyway")
    unset = dict.fromkeys(("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS"))
    result = subprocess.run([sys.executable, "-c", "from threadpoolctl import threadpool_info; import numpy; "
                             "print(max(i['num_threads'] for i in threadpool_info() if i['user_api'] == 'blas'))"],
                            capture_output=True, text=True, env=node_environment(**unset), timeout=TIMEOUT)
    assert int(result.stdout.split()[-1]) > 1
