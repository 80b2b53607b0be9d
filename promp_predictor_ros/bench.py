"""``promp-predictor bench``: the real-time budget of the predictors (issue 4).

What it measures, on synthetic libraries trained with :meth:`ProMPLibrary.train`
on random smooth demonstrations:

1. the latency of one ``update`` of the library method (its compiled kernel,
   and at the target sizes also its numpy code) and of the baseline (median,
   p99) for every D, N, M of the grid, at several sample counts k into a
   movement: a 2 s movement sampled at 1 kHz (k = 2000 at phase 1); and the
   library method at one phase reached after k samples, which tells the
   samples seen from the centers reached;
2. the same step done with ``movement_primitives`` 0.9.1 (condition on the
   latest observation, then the mean and variance over the horizon), D = 7, M = 25;
3. the ``promp_predictor`` node end to end: a publisher process sends 7-joint
   JointStates at 1 kHz over DDS into the node, run as a subprocess; samples
   dropped, latency from each message's stamp to the publish of its prediction
   (measured by the node) and to its receipt here;
4. the FLOPs of one library update, counted from the matrix sizes, and the time
   the same FLOPs take as dense numpy matmuls on this machine.

It prints a table with PASS/FAIL against the targets of issue 4 and can write
everything as JSON. The verdicts inform; the command exits 0 whatever they are.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .core import PARAMETERS, ProMPLibrary, make_predictor
from .core.predictors import BaselinePredictor, resolve_kernel

#: Samples of the synthetic movement: 2 s at 1 kHz, so sample k lies at phase k / 2000.
MOVEMENT_DURATION = 2.0
SAMPLE_RATE = 1000.0


@dataclass(frozen=True)
class BenchSettings:
    """Sizes of one benchmark run.

    Attributes
    ----------
    dofs, primitives, basis_sizes : tuple of int
        The grid of D, N and M.
    horizon : int
        Phases T of every prediction.
    movement_samples : int
        Samples of the synthetic movement (it reaches phase 1 at the last one).
    checkpoints : tuple of int
        Sample counts k at which latency is reported.
    window : int
        Library updates timed per checkpoint and movement: the ``window``
        samples up to k (at most k / 2).
    repetitions : int
        Movements driven through the library predictor per configuration.
    baseline_work : int
        The baseline is timed for about ``baseline_work / k`` updates at k
        (between ``min_updates`` and ``window``): its cost grows with k.
    min_updates : int
    peer_window : int
        movement_primitives steps timed per checkpoint.
    node_seconds : float
        Seconds of 1 kHz input into the node (0 skips the node).
    target : tuple of int
        (D, N, M) of the targets.
    """

    dofs: tuple = (1, 7)
    primitives: tuple = (2, 5, 10)
    basis_sizes: tuple = (15, 25, 35)
    horizon: int = 100
    movement_samples: int = 2000
    checkpoints: tuple = (100, 500, 1000, 2000)
    window: int = 200
    repetitions: int = 4
    baseline_work: int = 20000
    min_updates: int = 5
    peer_window: int = 50
    node_seconds: float = 30.0
    target: tuple = (7, 5, 25)

    @classmethod
    def quick(cls, node_seconds: float = 2.0) -> BenchSettings:
        """A tiny grid that runs in seconds (for tests); its numbers are not the targets' conditions."""
        return cls(dofs=(7,), primitives=(5,), basis_sizes=(25,), movement_samples=200,
                   checkpoints=(20, 100, 200), window=10, repetitions=1, baseline_work=200,
                   min_updates=3, peer_window=5, node_seconds=node_seconds)

    @property
    def half_checkpoint(self) -> int:
        """The checkpoint nearest the middle of the movement (k = 1000 of 2000)."""
        return min(self.checkpoints, key=lambda k: abs(k - self.movement_samples / 2))


# ------------------------------------------------------------------ synthetic data
def synthetic_demos(n_primitives: int, n_dofs: int, rng: np.random.Generator, n_demos: int = 8,
                    n_samples: int = 200):
    """Random smooth demonstrations of ``n_primitives`` primitives.

    Each primitive is, per DoF, a sum of three Gaussian bumps and a ramp with
    random amplitudes; its demos vary it by a random gain and offset per DoF
    and a smooth low-frequency wiggle.

    Returns
    -------
    demos : dict of str to list of ndarray (n_samples, n_dofs)
    timestamps : dict of str to list of ndarray (n_samples,)
        Over ``MOVEMENT_DURATION`` seconds.
    shapes : dict of str to callable
        ``shapes[name](phase) -> (len(phase), n_dofs)``, the noise-free shape.
    """
    phase = np.linspace(0.0, 1.0, n_samples)
    demos, stamps, shapes = {}, {}, {}
    for n in range(n_primitives):
        centers = rng.uniform(0.15, 0.85, 3)
        widths = rng.uniform(0.08, 0.25, 3)
        amplitudes = rng.normal(size=(3, n_dofs))
        ramp = rng.normal(size=n_dofs)

        def shape(z, centers=centers, widths=widths, amplitudes=amplitudes, ramp=ramp):
            z = np.asarray(z, dtype=float)[:, None]
            bumps = np.exp(-0.5 * ((z - centers) / widths) ** 2)            # (T, 3)
            return bumps @ amplitudes + z * ramp

        name = f"primitive{n}"
        base = shape(phase)
        group = []
        for _ in range(n_demos):
            gain = 1.0 + 0.05 * rng.normal(size=n_dofs)
            offset = 0.05 * rng.normal(size=n_dofs)
            wiggle = 0.02 * np.sin(2 * np.pi * (rng.uniform(0.5, 1.5) * phase[:, None] + rng.uniform(size=n_dofs)))
            group.append(gain * base + offset + wiggle)
        demos[name], shapes[name] = group, shape
        stamps[name] = [MOVEMENT_DURATION * phase for _ in range(n_demos)]
    return demos, stamps, shapes


def synthetic_library(n_primitives: int, n_dofs: int, n_basis: int, seed: int = 0):
    """A library trained on :func:`synthetic_demos`, its demos, and a movement to predict.

    Returns
    -------
    library : ProMPLibrary
    demos : dict of str to list of ndarray
    movement : callable
        ``movement(phase) -> (len(phase), n_dofs)``: the first primitive's
        shape with a gain and offset no demo had (values past phase 1 hold the
        end value).
    """
    rng = np.random.default_rng(seed)
    demos, stamps, shapes = synthetic_demos(n_primitives, n_dofs, rng)
    library = ProMPLibrary.train(demos, n_basis=n_basis, timestamps=stamps,
                                 dof_names=[f"joint{i + 1}" for i in range(n_dofs)])
    shape = shapes["primitive0"]
    gain, offset = 1.0 + 0.1 * rng.normal(size=n_dofs), 0.1 * rng.normal(size=n_dofs)

    def movement(phase):
        return gain * shape(np.clip(phase, 0.0, 1.0)) + offset

    return library, demos, movement


def movement_samples(movement, n_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Phases (n,) and values (n, D) of a movement sampled so that sample n lies at phase 1."""
    phases = np.arange(1, n_samples + 1) / n_samples
    return phases, np.ascontiguousarray(movement(phases))


# ----------------------------------------------------------------------- latency
def latency_stats(nanoseconds, cpu_nanoseconds=None) -> dict:
    """Median and p99 in microseconds of wall-clock durations in nanoseconds.

    With ``cpu_nanoseconds`` (the process CPU time of the same calls) also
    their median: where it is well below the wall-clock median, other
    processes took the core.
    """
    microseconds = np.asarray(nanoseconds, dtype=float) / 1e3
    stats = {"median_us": float(np.median(microseconds)), "p99_us": float(np.percentile(microseconds, 99)),
             "updates": int(microseconds.size)}
    if cpu_nanoseconds is not None:
        stats["cpu_median_us"] = float(np.median(np.asarray(cpu_nanoseconds, dtype=float) / 1e3))
    return stats


def _window(settings: BenchSettings, k: int) -> slice:
    """The library updates timed at checkpoint k: the last ``window`` (at most k / 2) of the first k."""
    size = max(1, min(settings.window, k // 2))
    return slice(k - size, k)


def time_library(library: ProMPLibrary, phases, values, settings: BenchSettings, kernel: str = "auto") -> dict:
    """Per-update latency of the library method (with ``kernel``) at each checkpoint.

    Every update of ``settings.repetitions`` movements is timed (after an
    untimed warm-up) and the windows before each checkpoint are kept.
    """
    predictor = make_predictor("library", library, kernel=kernel, horizon=settings.horizon)
    for phase, y in zip(phases[:100], values[:100]):
        predictor.update(phase, y)
    wall = np.empty((settings.repetitions, len(phases)), dtype=np.int64)
    cpu = np.empty_like(wall)
    clock, cpu_clock = time.perf_counter_ns, time.process_time_ns
    for repetition in range(settings.repetitions):
        predictor.reset()
        for i, (phase, y) in enumerate(zip(phases, values)):
            begin, cpu_begin = clock(), cpu_clock()
            predictor.update(phase, y)
            wall[repetition, i], cpu[repetition, i] = clock() - begin, cpu_clock() - cpu_begin
    return {k: latency_stats(wall[:, _window(settings, k)].ravel(), cpu[:, _window(settings, k)].ravel())
            for k in settings.checkpoints}


def time_library_at_phase(library: ProMPLibrary, movement, settings: BenchSettings, phase: float = 0.5) -> dict:
    """Per-update latency of the library method at one ``phase``, reached after k samples, for each checkpoint k.

    The movement is sampled so that sample k lies at ``phase``; the updates of
    the last 10 % of those k samples (a fixed share of the phase, so the same
    centers are reached) are timed until each k has 400 timings, the movements
    of the different k taking turns (so that a slow spell of a shared machine
    does not fall on one k only). It separates what the checkpoints of
    :func:`time_library` mix: the samples seen, and the centers reached (the
    via-points of Eq. 15).
    """
    predictor = make_predictor("library", library, horizon=settings.horizon)
    clock = time.perf_counter_ns
    phases = {k: np.arange(1, k + 1) * (phase / k) for k in settings.checkpoints}
    values = {k: movement(phases[k]) for k in settings.checkpoints}
    windows = {k: max(1, k // 10) for k in settings.checkpoints}
    needed = {k: max(settings.repetitions, math.ceil(400 / windows[k])) for k in settings.checkpoints}
    timings = {k: [] for k in settings.checkpoints}
    rounds = max(needed.values())
    for round_index in range(rounds):
        for k in settings.checkpoints:
            if round_index % (rounds // needed[k]) or len(timings[k]) >= needed[k] * windows[k]:
                continue                                 # each k's movements spread evenly over the rounds
            predictor.reset()
            for i, (z, y) in enumerate(zip(phases[k], values[k])):
                begin = clock()
                predictor.update(z, y)
                if i >= k - windows[k]:
                    timings[k].append(clock() - begin)
    return {k: latency_stats(timings[k]) for k in settings.checkpoints}


def prime_baseline(predictor: BaselinePredictor, phases, values) -> None:
    """Put a fresh baseline predictor in the state that updates with ``phases``, ``values`` leave.

    The baseline keeps nothing but the samples and recomputes everything from
    them at each update (that is its point), so storing the history is the
    same as feeding it, without the quadratic cost of doing so sample by
    sample. ``test_bench`` checks that both give the same next prediction.
    """
    count = len(phases)
    capacity = max(64, count)
    predictor.reset()
    predictor._phases = np.empty(capacity)
    predictor._values = np.empty((capacity, predictor.n_dofs))
    predictor._phases[:count], predictor._values[:count] = phases, values
    predictor.n_observations = count
    predictor.last_phase = float(phases[-1]) if count else None


def baseline_updates(settings: BenchSettings, k: int) -> int:
    """Updates of the baseline timed at checkpoint k (fewer where each is slow)."""
    return int(np.clip(round(settings.baseline_work / k), settings.min_updates, min(settings.window, k)))


def time_baseline(library: ProMPLibrary, phases, values, settings: BenchSettings) -> dict:
    """Per-update latency of the baseline at each checkpoint, the history primed up to the window."""
    predictor = make_predictor("baseline", library, horizon=settings.horizon)
    results = {}
    for k in settings.checkpoints:
        count = baseline_updates(settings, k)
        prime_baseline(predictor, phases[:k - count], values[:k - count])
        results[k] = _time_steps(lambda phase, y: predictor.update(phase, y), phases[k - count:k],
                                 values[k - count:k])
    return results


def _time_steps(step, phases, values) -> dict:
    """Latency stats of ``step(phase, y)`` over the given samples."""
    clock, cpu_clock = time.perf_counter_ns, time.process_time_ns
    wall, cpu = [], []
    for phase, y in zip(phases, values):
        begin, cpu_begin = clock(), cpu_clock()
        step(phase, y)
        wall.append(clock() - begin)
        cpu.append(cpu_clock() - cpu_begin)
    return latency_stats(wall, cpu)


def train_peer(demos, n_basis: int, n_steps: int = 100):
    """movement_primitives' ProMP trained by its own ``imitate`` on one primitive's demos.

    The demos are resampled to ``n_steps`` samples each (its EM works on
    (n_steps D)-square matrices per demo).
    """
    from movement_primitives.promp import ProMP

    group = np.array([_resample(demo, n_steps) for demo in demos])          # (n_demos, n_steps, D)
    n_demos, n_steps, n_dofs = group.shape
    promp = ProMP(n_dims=n_dofs, n_weights_per_dim=n_basis)
    # imitate normalizes the time arrays in place: give it its own.
    promp.imitate(np.tile(np.linspace(0.0, 1.0, n_steps), (n_demos, 1)), group)
    return promp


def _resample(values, n_samples: int) -> np.ndarray:
    """``values`` (T, D), sampled uniformly over the movement, at ``n_samples`` uniform phases."""
    source = np.linspace(0.0, 1.0, len(values))
    target = np.linspace(0.0, 1.0, n_samples)
    return np.stack([np.interp(target, source, column) for column in np.asarray(values).T], axis=1)


def time_peer(promp, phases, values, observation_variance, settings: BenchSettings) -> dict:
    """Latency of the movement_primitives step at each checkpoint.

    One step: condition the trained ProMP on the latest observation (with the
    observation noise the library method assumes), then its mean and variance
    over the horizon.
    """
    horizon = np.linspace(0.0, 1.0, settings.horizon)
    observation_cov = np.diag(observation_variance)

    def step(phase, y):
        conditioned = promp.condition_position(y, y_cov=observation_cov, t=phase)
        conditioned.mean_trajectory(horizon)
        conditioned.var_trajectory(horizon)

    results = {}
    for k in settings.checkpoints:
        count = max(1, min(settings.peer_window, k // 2))
        results[k] = _time_steps(step, phases[k - count:k], values[k - count:k])
    return results


# ------------------------------------------------------------------------- FLOPs
def library_update_flops(n_dofs: int, n_primitives: int, n_basis: int, horizon: int) -> dict:
    """FLOPs of one library update as the compiled kernel does it (:func:`.core.compiled.library_step`).

    Counted from the sizes at the end of a movement, the most expensive update:
    Eq. 15 conditions on the centers already reached (c_m <= t_k) and the last
    observation, K = M + 1 via-points once every center is reached (fewer
    earlier). A product of (a, b) and (b, c) is 2abc FLOPs, a multiply-add 2.
    The via-point rows at the centers come from the precomputed Psi_c Sigma_n
    and Psi_c Sigma_n Psi_c^T (a sum over primitives), the psi row from
    Sigma_f; the factorization is a Cholesky (K^3 / 3) and a forward
    substitution on the M cross columns and the residual (K^2 (M + 1)); the
    horizon variance is the product of the (T, M (M + 1) / 2) basis-pair
    products with the packed covariances. Element-wise work on (N, D, M)
    arrays and smaller (the fit of Eq. 8, the likelihoods of Eq. 11) is left out.

    Returns
    -------
    dict of str to int
        FLOPs per operation, and ``total``.
    """
    d, n, m, t = n_dofs, n_primitives, n_basis, horizon
    k = m + 1
    terms = {
        "rls_gain (P psi)": 2 * m * m,
        "rls_covariance (P - g p^T)": 2 * m * m,
        "target_values (w_hat Psi_c^T)": 2 * d * m * m,
        "blend_covariance (sum_n c_nd Sigma_nd)": 2 * n * d * m * m,
        "cross (sum_n c_nd Psi_c Sigma_nd; psi Sigma_f)": 2 * d * (n * (k - 1) * m + m * m),
        "innovation (sum_n c_nd Psi_c Sigma_nd Psi_c^T; psi row)": 2 * d * (n * (k - 1) ** 2 + k * m),
        "solve (Cholesky, forward substitution)": d * (round(k ** 3 / 3) + k * k * (m + 1)),
        "posterior_covariance (A^T A)": 2 * d * k * m * m,
        "horizon_mean (Psi_h w^T)": 2 * t * m * d,
        "horizon_variance (pairs @ packed Sigma)": 2 * t * (m * (m + 1) // 2) * d,
    }
    terms["total"] = sum(terms.values())
    return terms


def _best_seconds(function, repeats: int) -> float:
    function()
    best = np.inf
    for _ in range(repeats):
        begin = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - begin)
    return best


def dense_matmul_rates(n_dofs: int, n_basis: int, horizon: int, large: int = 512) -> dict:
    """Achieved GFLOP/s of numpy matmuls: a large square one and one of the update's size.

    The second is the update's largest product, the (T, M (M + 1) / 2)
    basis-pair products times the packed (M (M + 1) / 2, D) covariances of the
    horizon variance, timed in batches of about 5 MFLOP (at least 10
    products). Each rate is the best of 5 runs.
    """
    rng = np.random.default_rng(0)
    a, b = rng.random((large, large)), rng.random((large, large))
    large_rate = 2 * large ** 3 / _best_seconds(lambda: a @ b, 5) / 1e9
    n_pairs = n_basis * (n_basis + 1) // 2
    pairs, packed = rng.random((horizon, n_pairs)), rng.random((n_pairs, n_dofs))
    flops = 2 * horizon * n_pairs * n_dofs
    repeats = max(10, int(5e6 / max(flops, 1)))

    def batch():
        for _ in range(repeats):
            pairs @ packed

    small_rate = repeats * flops / _best_seconds(batch, 5) / 1e9
    return {f"square_{large}": large_rate, "update_sized": small_rate}


def flop_report(settings: BenchSettings, library_latency: dict | None) -> dict:
    """The FLOP count of the target configuration and what it costs as dense matmuls."""
    d, n, m = settings.target
    terms = library_update_flops(d, n, m, settings.horizon)
    rates = dense_matmul_rates(d, m, settings.horizon)
    report = {"n_dofs": d, "n_primitives": n, "n_basis": m, "horizon": settings.horizon, "via_points": m + 1,
              "flops": terms, "dense_gflops": rates,
              "dense_time_us": {name: terms["total"] / (rate * 1e9) * 1e6 for name, rate in rates.items()}}
    if library_latency:
        median = max(stats["median_us"] for stats in library_latency.values())
        report["measured_median_us"] = median
        report["achieved_gflops"] = terms["total"] / (median * 1e-6) / 1e9
        report["slowdown_vs_dense"] = {name: median / t for name, t in report["dense_time_us"].items()}
    return report


# ---------------------------------------------------------------------- machine
def blas_info() -> list:
    """The BLAS/LAPACK libraries and thread counts threadpoolctl sees."""
    from threadpoolctl import threadpool_info

    keys = ("user_api", "internal_api", "version", "num_threads", "threading_layer", "architecture")
    return [{key: info.get(key) for key in keys} for info in threadpool_info()]


def cpu_model() -> str:
    """The CPU model name (as ``lscpu`` shows it)."""
    try:
        output = subprocess.run(["lscpu"], capture_output=True, text=True, check=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return platform.processor() or "unknown"
    for line in output.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def machine_info() -> dict:
    """What the numbers depend on: CPU, cores, load, Python, numpy and BLAS."""
    return {
        "cpu": cpu_model(), "cores": os.cpu_count(), "usable_cores": len(os.sched_getaffinity(0)),
        "load_average_at_start": list(os.getloadavg()), "python": platform.python_version(),
        "numpy": np.__version__, "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
        "blas": blas_info(),
    }


# -------------------------------------------------------------------------- node
def default_domain_id() -> int:
    """A ROS domain for the node run, 101..200, derived from the process id (tests use 1..100)."""
    return 101 + os.getpid() % 100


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
        publisher = node.create_publisher(JointState, "/observations", qos_profile_sensor_data)
        connection.send("ready")
        if connection.recv() != "go":
            return
        period = 1.0 / rate
        message = JointState(name=[f"joint{i + 1}" for i in range(values.shape[1])])
        stamps = []
        start = time.perf_counter()
        for i in range(int(round(seconds * rate))):
            delay = start + i * period - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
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

        from .subscription_thread import SubscriptionThread

        self.node = Node("promp_predictor_bench", context=context)
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.mean_topic = f"/{node_name}/mean"
        self.mean_receipts = []
        self.trajectory_latencies = []
        self.periods = []
        self.diagnostics = None
        # Raw: the receipt time is all that is kept of ~/mean.
        self.mean_thread = SubscriptionThread(self.node, Float64MultiArray, self.mean_topic,
                                              lambda _: self.mean_receipts.append(time.time_ns()), reliable,
                                              raw=True)
        self.node.create_subscription(JointTrajectory, f"/{node_name}/trajectory", self._on_trajectory, reliable)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, reliable)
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
        return (self.node.count_subscribers("/observations") > 0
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

    from .node import interrupt

    node_name = "promp_predictor"
    environment = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    if blas_threads:
        environment["OPENBLAS_NUM_THREADS"] = str(blas_threads)
    log = tempfile.NamedTemporaryFile("w+", prefix="promp_bench_node_", suffix=".log", delete=False)
    process = subprocess.Popen(
        [sys.executable, "-m", "promp_predictor_ros.node", "--ros-args",
         "-p", f"library_path:={library_path}", "-p", "start_mode:=first_sample"],
        env=environment, stdout=log, stderr=subprocess.STDOUT)
    connection, publisher_end = multiprocessing.get_context("spawn").Pipe()
    publisher = multiprocessing.get_context("spawn").Process(
        target=publish_joint_states, args=(domain_id, values, rate, seconds, publisher_end), daemon=True)
    publisher.start()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    executor = SingleThreadedExecutor(context=context)
    probe = _NodeProbe(context, node_name)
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


# ----------------------------------------------------------------------- targets
def evaluate_targets(results: dict, settings: BenchSettings) -> list:
    """PASS/FAIL of each target of issue 4 (None where the run did not measure it)."""
    d, n, m = settings.target
    library = _cell(results, "library", d, n, m)
    baseline = _cell(results, "baseline", d, n, m)
    first, last, half = settings.checkpoints[0], settings.checkpoints[-1], settings.half_checkpoint
    targets = []

    def add(name, value, limit, passed):
        targets.append({"target": name, "value": value, "limit": limit, "passed": passed})

    if library:
        worst_median = max(s["median_us"] for s in library.values())
        worst_p99 = max(s["p99_us"] for s in library.values())
        add(f"library median, worst k (D={d} N={n} M={m})", f"{worst_median:.0f} us", "<= 200 us",
            worst_median <= 200)
        add("library p99, worst k", f"{worst_p99:.0f} us", "<= 500 us", worst_p99 <= 500)
        growth = library[last]["median_us"] / library[first]["median_us"]
        add(f"library flat in k (median k={last} / k={first})", f"{growth:.2f}x", "<= 1.5x", growth <= 1.5)
        at_phase = results.get("library_at_phase")
        if at_phase:
            cells = {int(k): stats for k, stats in at_phase["checkpoints"].items()}
            growth = cells[last]["median_us"] / cells[first]["median_us"]
            add(f"library flat in samples seen at phase {at_phase['phase']:g} (median k={last} / k={first})",
                f"{growth:.2f}x", "<= 1.5x", growth <= 1.5)
        peer = results.get("movement_primitives")
        if peer:
            peer_median = float(np.median([s["median_us"] for s in peer["latency"].values()]))
            speedup = peer_median / worst_median
            add("speed-up over movement_primitives", f"{speedup:.1f}x", ">= 30x", speedup >= 30)
        if baseline and half in baseline and half in library:
            slowdown = baseline[half]["median_us"] / library[half]["median_us"]
            add(f"baseline / library at k={half}", f"{slowdown:.1f}x", ">= 10x", slowdown >= 10)
    node = results.get("node")
    if node and "error" not in node:
        add("node samples dropped at 1 kHz", str(node["dropped"]), "0", node["dropped"] == 0)
        # Over every message: stamp to receipt here, which bounds stamp to publish from above, when every
        # prediction came back in order; else the worst per-second p99 the node reported.
        if node["order_matched"]:
            p99_ms = node["latency_mean"]["p99_us"] / 1e3
            add(f"node stamp-to-publish p99 (<= stamp-to-receipt p99 of all {node['sent']})", f"{p99_ms:.2f} ms",
                "<= 5 ms", p99_ms <= 5)
        elif node["stamp_to_publish"]["worst_p99_ms"] is not None:
            p99_ms = node["stamp_to_publish"]["worst_p99_ms"]
            add("node stamp-to-publish p99 (worst second)", f"{p99_ms:.2f} ms", "<= 5 ms", p99_ms <= 5)
        else:
            add("node stamp-to-publish p99", "no prediction published", "<= 5 ms", False)
    return targets


def _cell(results: dict, method: str, d: int, n: int, m: int) -> dict | None:
    """The checkpoints of ``method`` (the library method with its default kernel) at D, N, M."""
    kernel = results["library_kernel"] if method == "library" else "numpy"
    for row in results["latency"]:
        if (row["method"], row["kernel"], row["n_dofs"], row["n_primitives"], row["n_basis"]) == (
                method, kernel, d, n, m):
            return {int(k): stats for k, stats in row["checkpoints"].items()}
    return None


# ------------------------------------------------------------------------ report
def format_report(results: dict, settings: BenchSettings) -> str:
    """The readable tables of a run."""
    machine = results["machine"]
    lines = [f"machine: {machine['cpu']}, {machine['cores']} cores, load {machine['load_average_at_start'][0]:.2f}; "
             f"numpy {machine['numpy']}; "
             + "; ".join(f"{b['internal_api']} {b['version']} {b['num_threads']} threads ({b['architecture']})"
                         for b in machine["blas"])]
    ks = settings.checkpoints
    lines += ["", f"per-update latency, median / p99 in us (horizon T={settings.horizon}; "
                  f"k samples into a {settings.movement_samples}-sample movement)",
              f"{'method':<18}{'D':>3}{'N':>4}{'M':>4}" + "".join(f"{'k=' + str(k):>18}" for k in ks)]

    def cells(checkpoints):
        return "".join(f"{checkpoints[k]['median_us']:>9.0f} /{checkpoints[k]['p99_us']:>7.0f}" for k in ks)

    for row in results["latency"]:
        label = row["method"] if row["method"] == "baseline" else f"library ({row['kernel']})"
        lines.append(f"{label:<18}{row['n_dofs']:>3}{row['n_primitives']:>4}{row['n_basis']:>4}"
                     f"{cells(row['checkpoints'])}")
    peer = results.get("movement_primitives")
    if peer:
        lines.append(f"{'mp 0.9.1':<18}{peer['n_dofs']:>3}{'-':>4}{peer['n_basis']:>4}{cells(peer['latency'])}")
    at_phase = results.get("library_at_phase")
    if at_phase:
        lines += ["", f"library ({at_phase['kernel']}) at phase {at_phase['phase']:g}, reached after k samples "
                      "(the same centers reached at every k):",
                  f"{'':<18}{at_phase['n_dofs']:>3}{at_phase['n_primitives']:>4}{at_phase['n_basis']:>4}"
                  f"{cells(at_phase['checkpoints'])}"]
    flops = results["flops"]
    lines += ["", f"FLOPs of one library update (D={flops['n_dofs']} N={flops['n_primitives']} M={flops['n_basis']} "
                  f"T={flops['horizon']}, K={flops['via_points']} via-points):"]
    lines += [f"  {name:<48}{count:>12,d}" for name, count in flops["flops"].items()]
    for name, rate in flops["dense_gflops"].items():
        lines.append(f"  dense matmul {name}: {rate:.1f} GFLOP/s -> the update's FLOPs in "
                     f"{flops['dense_time_us'][name]:.1f} us")
    if "measured_median_us" in flops:
        lines.append(f"  measured {flops['measured_median_us']:.0f} us per update = "
                     f"{flops['achieved_gflops']:.2f} GFLOP/s, "
                     + ", ".join(f"{x:.0f}x the {name} time" for name, x in flops["slowdown_vs_dense"].items()))
    node = results.get("node")
    if node:
        lines.append("")
        if "error" in node:
            lines.append(f"node: not measured: {node['error']}")
        else:
            lines.append(f"node at {node['rate_hz']:.0f} Hz for {node['seconds']:g} s: sent {node['sent']}, "
                         f"node received {node['received_by_node']}, processed {node['processed']}, "
                         f"dropped {node['dropped']}; predictions received {node['predictions_received']}")
            published = node["stamp_to_publish"]
            if published["periods"]:
                lines.append(f"  stamp -> publish (the node's own, {published['periods']} periods of 1 s): median "
                             f"{published['median_ms']:.2f} ms, worst p99 {published['worst_p99_ms']:.2f} ms, "
                             f"max {published['max_ms']:.2f} ms")
            for key, label in (("latency_mean", "stamp -> ~/mean receipt"),
                               ("latency_trajectory", "stamp -> ~/trajectory receipt")):
                if node[key]:
                    note = ("" if key != "latency_mean" or node["order_matched"]
                            else " (samples were lost, so not order-matched: an upper bound)")
                    lines.append(f"  {label}: median {node[key]['median_us'] / 1e3:.2f} ms, "
                                 f"p99 {node[key]['p99_us'] / 1e3:.2f} ms ({node[key]['updates']} messages){note}")
            if node["node_cpu_percent"] is not None:
                lines.append(f"  the node process used {node['node_cpu_percent']:.0f} % of one core while it ran")
            if node["node_update_latency_median_ms"] is not None:
                lines.append(f"  the node's own callback time (its /diagnostics): median "
                             f"{node['node_update_latency_median_ms']:.3f} ms")
    lines += ["", "targets (issue 4; informational):"]
    for target in results["targets"]:
        verdict = "PASS" if target["passed"] else "FAIL"
        lines.append(f"  {verdict}  {target['target']}: {target['value']} (target {target['limit']})")
    return "\n".join(lines)


# ----------------------------------------------------------------------- running
def run_bench(settings: BenchSettings, seed: int = 0, domain_id: int | None = None, blas_threads: int = 1,
              progress=print) -> dict:
    """Run every measurement of ``settings`` and return the results (see :func:`format_report`).

    ``blas_threads`` > 0 limits BLAS to that many threads in this process and
    in the node (0 leaves them as found): OpenBLAS threads that wait for a core
    another process holds turn 0.2 ms factorizations into 100 ms ones.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=blas_threads or None):
        return _run_bench(settings, seed, domain_id, blas_threads, progress)


def _run_bench(settings, seed, domain_id, blas_threads, progress) -> dict:
    kernel = resolve_kernel("auto")
    results = {"machine": machine_info(), "settings": asdict(settings), "blas_threads_limit": blas_threads,
               "library_kernel": kernel, "latency": []}
    observation_noise = next(s.default for s in PARAMETERS["library"] if s.name == "observation_noise")
    target_latency = None
    for d in settings.dofs:
        for n in settings.primitives:
            for m in settings.basis_sizes:
                library, demos, movement = synthetic_library(n, d, m, seed)
                phases, values = movement_samples(movement, settings.movement_samples)
                progress(f"D={d} N={n} M={m}: library ...")
                library_latency = time_library(library, phases, values, settings)
                progress(f"D={d} N={n} M={m}: baseline ...")
                rows = [("library", kernel, library_latency),
                        ("baseline", "numpy", time_baseline(library, phases, values, settings))]
                if (d, n, m) == settings.target:
                    target_latency = library_latency
                    if kernel == "compiled":
                        progress(f"D={d} N={n} M={m}: library, numpy kernel ...")
                        rows.insert(1, ("library", "numpy",
                                        time_library(library, phases, values, settings, kernel="numpy")))
                for method, row_kernel, latency in rows:
                    results["latency"].append({"method": method, "kernel": row_kernel, "n_dofs": d,
                                               "n_primitives": n, "n_basis": m, "horizon": settings.horizon,
                                               "checkpoints": latency})
    d, n, m = settings.target
    library, demos, movement = synthetic_library(n, d, m, seed)
    progress(f"D={d} N={n} M={m}: library at phase 0.5 after k samples ...")
    results["library_at_phase"] = {"phase": 0.5, "kernel": kernel, "n_dofs": d, "n_primitives": n, "n_basis": m,
                                   "checkpoints": time_library_at_phase(library, movement, settings)}
    phases, values = movement_samples(movement, settings.movement_samples)
    progress(f"movement_primitives D={d} M={m} ...")
    peer = train_peer(demos["primitive0"], m)
    observation_variance = (observation_noise * library.data_scale()) ** 2
    results["movement_primitives"] = {"version": _version("movement_primitives"), "n_dofs": d, "n_basis": m,
                                      "horizon": settings.horizon,
                                      "latency": time_peer(peer, phases, values, observation_variance, settings)}
    progress("FLOPs ...")
    results["flops"] = flop_report(settings, target_latency)
    if settings.node_seconds > 0:
        progress(f"node at 1 kHz for {settings.node_seconds:g} s ...")
        with tempfile.TemporaryDirectory(prefix="promp_bench_") as folder:
            path = Path(folder) / "library.npz"
            library.save(path)
            node_values = movement(np.arange(int(SAMPLE_RATE * MOVEMENT_DURATION * 1.2)) /
                                   (SAMPLE_RATE * MOVEMENT_DURATION))
            try:
                results["node"] = measure_node(path, node_values, settings.node_seconds,
                                               default_domain_id() if domain_id is None else domain_id,
                                               blas_threads)
            except RuntimeError as error:
                results["node"] = {"error": str(error)}
    results["machine"]["load_average_at_end"] = list(os.getloadavg())
    results["targets"] = evaluate_targets(results, settings)
    return results


def _version(package: str) -> str:
    from importlib.metadata import version

    return version(package)


#: ROS domain ids Fast DDS can map to ports.
MAX_DOMAIN_ID = 232


def cmd_bench(args) -> int:
    """``promp-predictor bench``: see :func:`run_bench`; every argument is checked before anything runs."""
    settings = (BenchSettings.quick(node_seconds=args.node_seconds if args.node_seconds is not None else 2.0)
                if args.quick else BenchSettings(node_seconds=args.node_seconds
                                                 if args.node_seconds is not None else 30.0))
    if not (math.isfinite(settings.node_seconds) and settings.node_seconds >= 0):
        raise ValueError(f"--node-seconds must be a finite number >= 0, got {settings.node_seconds:g}")
    if args.blas_threads < 0:
        raise ValueError(f"--blas-threads must be >= 0, got {args.blas_threads}")
    if args.domain_id is not None and not 0 <= args.domain_id <= MAX_DOMAIN_ID:
        raise ValueError(f"--domain-id must be in [0, {MAX_DOMAIN_ID}], got {args.domain_id}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    results = run_bench(settings, seed=args.seed, domain_id=args.domain_id, blas_threads=args.blas_threads,
                        progress=lambda text: print(text, file=sys.stderr, flush=True))
    print(format_report(results, settings))
    if args.json:
        out = Path(args.json)
        out.write_text(json.dumps(results, indent=2, default=_json_default))
        print(f"wrote {out}")
    return 0


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def register(subparsers) -> None:
    """Add ``promp-predictor bench``."""
    bench = subparsers.add_parser(
        "bench", help="time the predictors, movement_primitives and the node at 1 kHz (issue 4 targets)",
        description="Per-update latency of both methods over a grid of D, N, M at several k, the "
                    "movement_primitives step, the node end to end at 1 kHz, and the FLOPs of an update.")
    bench.add_argument("--json", metavar="OUT", help="also write every number to this JSON file")
    bench.add_argument("--quick", action="store_true", help="a tiny grid in seconds (numbers not comparable)")
    bench.add_argument("--node-seconds", type=float, help="seconds of 1 kHz input into the node "
                                                          "(default 30, 2 with --quick; 0 skips the node)")
    bench.add_argument("--domain-id", type=int, help="ROS domain of the node run (default 101 + pid %% 100)")
    bench.add_argument("--blas-threads", type=int, default=1,
                       help="BLAS threads of the benchmark and the node (default 1: one core; 0 leaves them as "
                            "found)")
    bench.add_argument("--seed", type=int, default=0, help="seed of the synthetic libraries (default 0)")
    bench.set_defaults(func=cmd_bench)
