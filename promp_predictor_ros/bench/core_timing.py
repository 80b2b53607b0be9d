"""The timing of the core: synthetic libraries and movements, and the latency of one update of each method.

Every predictor is built and driven through the public core API only
(``make_predictor``, ``update``, ``reset``), except :func:`prime_baseline`,
which fills the baseline's sample history directly.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..core import BaselinePredictor, ProMPLibrary, make_predictor
from ..core.timing import make_timed_predictor
from .settings import MOVEMENT_DURATION, BenchSettings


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


def movement_samples(movement, n_samples: int, total: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Phases and values (total, D) of a movement sampled so that sample ``n_samples`` lies at phase 1.

    ``total`` samples (default ``n_samples``); more run past phase 1.
    """
    phases = np.arange(1, (n_samples if total is None else total) + 1) / n_samples
    return phases, np.ascontiguousarray(movement(phases))


# ----------------------------------------------------------------------- latency
def latency_stats(nanoseconds, cpu_nanoseconds=None) -> dict:
    """Median and p99 in microseconds of wall-clock durations in nanoseconds.

    With ``cpu_nanoseconds`` (the process CPU time of the same calls) also
    their median and p99: where they are well below the wall-clock ones,
    other processes took the core.
    """
    microseconds = np.asarray(nanoseconds, dtype=float) / 1e3
    stats = {"median_us": float(np.median(microseconds)), "p99_us": float(np.percentile(microseconds, 99)),
             "updates": int(microseconds.size)}
    if cpu_nanoseconds is not None:
        cpu_microseconds = np.asarray(cpu_nanoseconds, dtype=float) / 1e3
        stats["cpu_median_us"] = float(np.median(cpu_microseconds))
        stats["cpu_p99_us"] = float(np.percentile(cpu_microseconds, 99))
    return stats


def _window(settings: BenchSettings, k: int) -> slice:
    """The library updates timed at checkpoint k: the last ``window`` (at most k / 2) of the first k."""
    size = max(1, min(settings.window, k // 2))
    return slice(k - size, k)


def time_library(library: ProMPLibrary, phases, values, settings: BenchSettings, kernel: str) -> dict:
    """Per-update latency of the library method (with ``kernel``) at each checkpoint and in each phase bin.

    Every update of ``settings.repetitions`` movements (``phases``, ``values``
    from :func:`movement_samples`, to phase ``1 + overrun``) is timed after an
    untimed warm-up.

    Returns
    -------
    dict
        ``checkpoints``: k to the latency stats of the windows before sample
        k; ``phase_bins``: :func:`phase_bin_stats` of every update.
    """
    predictor = make_predictor("library", library, kernel=kernel, horizon=settings.horizon)
    wall, cpu = _time_movements(predictor, predictor.update, phases, values, settings.repetitions)
    return {"checkpoints": {k: latency_stats(wall[:, _window(settings, k)].ravel(),
                                             cpu[:, _window(settings, k)].ravel())
                            for k in settings.checkpoints},
            "phase_bins": phase_bin_stats(wall, phases, settings.phase_bins)}


def time_library_live(library: ProMPLibrary, phases, values, settings: BenchSettings, kernel: str) -> dict:
    """Per-sample latency of the node's predictor fed by time, in each phase bin of whole movements.

    The predictor the node runs by default (the timing layer over the calibrated library method: the movement's
    duration estimated online, a phase per primitive, calibrated bands) is fed ``observe(t, y)`` at the
    library's mean duration (``t = phase * duration``), every sample of ``settings.repetitions`` movements
    timed after an untimed warm-up; the bins are of the true phase.
    """
    predictor = make_timed_predictor("library", library, kernel=kernel, horizon=settings.horizon, calibration=True)
    wall, cpu = _time_movements(predictor, predictor.observe, np.asarray(phases) * library.duration, values,
                                settings.repetitions)
    return {"phase_bins": phase_bin_stats(wall, phases, settings.phase_bins, np.asarray(cpu))}


def _time_movements(predictor, feed, arguments, values, repetitions: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall-clock and CPU ns, each (repetitions, n), of every ``feed(argument, y)`` of ``repetitions`` movements,
    ``predictor`` reset before each, after an untimed warm-up on the first 100 samples."""
    for argument, y in zip(arguments[:100], values[:100]):
        feed(argument, y)
    wall = np.empty((repetitions, len(arguments)), dtype=np.int64)
    cpu = np.empty_like(wall)
    clock, cpu_clock = time.perf_counter_ns, time.process_time_ns
    for repetition in range(repetitions):
        predictor.reset()
        for i, (argument, y) in enumerate(zip(arguments, values)):
            begin, cpu_begin = clock(), cpu_clock()
            feed(argument, y)
            wall[repetition, i], cpu[repetition, i] = clock() - begin, cpu_clock() - cpu_begin
    return wall, cpu


def phase_bin_stats(nanoseconds, phases, n_bins: int, cpu_nanoseconds=None) -> list:
    """Latency stats of the updates of whole movements in ``n_bins`` consecutive phase bins.

    Parameters
    ----------
    nanoseconds : ndarray, shape (movements, n)
        The duration of every update of each movement.
    cpu_nanoseconds : ndarray, shape (movements, n), optional
        Their process CPU time, for :func:`latency_stats`.
    phases : ndarray, shape (n,)
        Their phases, increasing.
    n_bins : int
        Bins of (nearly) equal sample counts: of equal phase width when the
        phases are uniform.

    Returns
    -------
    list of dict
        Per bin, in phase order: ``phase_from`` (the phase of the sample
        before the bin, 0 for the first) and ``phase_to`` (its last sample's
        phase), so the bin is (phase_from, phase_to], and the
        :func:`latency_stats` of its updates of every movement.
    """
    nanoseconds = np.asarray(nanoseconds)
    bins = []
    for indices in np.array_split(np.arange(len(phases)), n_bins):
        if not len(indices):
            continue
        bins.append({"phase_from": float(phases[indices[0] - 1]) if indices[0] else 0.0,
                     "phase_to": float(phases[indices[-1]]),
                     **latency_stats(nanoseconds[:, indices].ravel(),
                                     None if cpu_nanoseconds is None else cpu_nanoseconds[:, indices].ravel())})
    return bins


def time_library_at_phase(library: ProMPLibrary, movement, settings: BenchSettings, kernel: str) -> dict:
    """Per-update latency of the library method at ``settings.flat_phase``, reached after k samples, per checkpoint k.

    The movement is sampled so that sample k lies at that phase; the updates of
    the last 10 % of those k samples (a fixed share of the phase, so the same
    centers are reached) are timed until each k has 400 timings, the movements
    of the different k taking turns (so that a slow spell of a shared machine
    does not fall on one k only). It separates what the checkpoints of
    :func:`time_library` mix: the samples seen, and the centers reached (the
    via-points of Eq. 15).
    """
    predictor = make_predictor("library", library, kernel=kernel, horizon=settings.horizon)
    clock = time.perf_counter_ns
    phases = {k: np.arange(1, k + 1) * (settings.flat_phase / k) for k in settings.checkpoints}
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
        results[k] = time_steps(predictor.update, phases[k - count:k], values[k - count:k])
    return results


def time_steps(step, phases, values) -> dict:
    """Latency stats of ``step(phase, y)`` over the given samples."""
    clock, cpu_clock = time.perf_counter_ns, time.process_time_ns
    wall, cpu = [], []
    for phase, y in zip(phases, values):
        begin, cpu_begin = clock(), cpu_clock()
        step(phase, y)
        wall.append(clock() - begin)
        cpu.append(cpu_clock() - cpu_begin)
    return latency_stats(wall, cpu)
