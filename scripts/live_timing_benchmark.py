"""LASA handwriting fed by time: live duration estimate vs the true duration, both methods, one run.

    .venv/bin/python scripts/live_timing_benchmark.py [--json out/live_timing.json] [--params P.yaml]

The library of :mod:`promp_predictor_ros.lasa` (5 shapes, 5 demos each, trained
with their recorded time stamps) and its test sets (held-out demos of the
library shapes; every demo of the novel shapes) are fed sample by sample with
their recorded stamps through ``TimedPredictor.observe``:

* ``true``: the duration is the movement's own (phase = t / duration);
* ``live``: the duration is estimated online (SpeedBank for the library
  method, Dermy et al.'s maximum-likelihood time modulation for the baseline);
* ``fixed``: the library's mean duration for every movement (the node before
  live timing).

Errors are over the true remainder in time at 25/50/75 % observed. Printed:
per group and method the mean errors, the live/true ratio per movement (its
geometric mean over the group and the worst movement), ±2 sd coverage and CRPS,
and the estimated duration's error. Nothing read from LASA is written anywhere
but stdout and ``--json`` (its licence forbids redistribution).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from timing_designs import DESIGNS

from promp_predictor_ros.cli_support import load_params_file
from promp_predictor_ros.core import METHODS, ProMPLibrary
from promp_predictor_ros.core.calibration import with_calibration_spreads
from promp_predictor_ros.core.parameters import method_parameters
from promp_predictor_ros.core.timed_evaluation import evaluate_in_time
from promp_predictor_ros.core.timing import (
    TIMING_NAMES,
    make_timed_predictor,
    split_timing_parameters,
    with_duration_errors,
)
from promp_predictor_ros.lasa import (
    FRACTIONS,
    LIBRARY_SHAPES,
    N_SAMPLES,
    NOVEL_SHAPES,
    TRAIN_DEMOS,
    load_lasa,
    load_shape,
    train_library,
)

TIMINGS = ("true", "live", "fixed")
DATASETS = ("lasa", "bags")
#: Speeds of the bundled test bags' draws of the library movements (make_bags.py: 1x, then TEST_SPEEDS).
BAG_SPEEDS = (1.0, 0.7, 1.4)
#: The bundled bags: demonstrations, test movements, observation topic.
BAGS = (("arm_demos", "arm_test", "/joint_states"), ("point_demos", "point_test", "/tool_tip"))
ROOT = Path(__file__).resolve().parent.parent


@dataclass
class TestMovement:
    name: str
    times: np.ndarray
    values: np.ndarray


def lasa_data(n_samples: int = N_SAMPLES):
    """The LASA benchmark's library (trained with stamps) and test sets: ``held_out`` and ``novel``."""
    dataset = load_lasa()
    shapes = {s: load_shape(dataset, s, n_samples) for s in (*LIBRARY_SHAPES, *NOVEL_SHAPES)}
    library = train_library({s: shapes[s][:TRAIN_DEMOS] for s in LIBRARY_SHAPES})
    tests = {"held_out": [d for s in LIBRARY_SHAPES for d in shapes[s][TRAIN_DEMOS:]],
             "novel": [d for s in NOVEL_SHAPES for d in shapes[s]]}
    training = ({s: [d.positions for d in shapes[s][:TRAIN_DEMOS]] for s in LIBRARY_SHAPES},
                {s: [d.times for d in shapes[s][:TRAIN_DEMOS]] for s in LIBRARY_SHAPES})
    return [(library, {group: [TestMovement(f"{d.shape}#{d.index}", d.times, d.positions) for d in demos]
                       for group, demos in tests.items()}, training)]


def bag_data(stride: int = 1):
    """Per bundled bag pair: the library retrained from its demo bag with stamps, its test movements at their
    recorded stamps (every ``stride``-th sample), grouped ``in_library@<speed>`` (the bag's draws of the library
    movements at each of :data:`BAG_SPEEDS`, in its order) and ``novel``, and its training (demos, stamps)."""
    from promp_predictor_ros.bagtools import demos_from_bag, movements_from_bag

    data = []
    for demos_bag, test_bag, topic in BAGS:
        demos, stamps, names = demos_from_bag(ROOT / "bags" / demos_bag, topic, marker_topic="/movement_markers")
        library = ProMPLibrary.train(demos, n_basis=25, timestamps=stamps, dof_names=names)
        library = with_calibration_spreads(with_duration_errors(library, demos, stamps), demos, stamps)
        movements, _ = movements_from_bag(ROOT / "bags" / test_bag, topic, marker_topic="/movement_markers",
                                          dof_names=names)
        tests, draws = {}, {}
        for movement in movements:
            times = movement.stamps[::stride] - movement.stamps[0]
            if movement.primitive in library.names:
                speed = BAG_SPEEDS[draws.setdefault(movement.primitive, 0)]
                draws[movement.primitive] += 1
                group, name = f"in_library@{speed:g}", f"{movement.primitive}@{speed:g}"
            else:
                group, name = "novel", movement.primitive
            tests.setdefault(group, []).append(TestMovement(name, times, movement.values[::stride]))
        data.append((library, tests, (demos, stamps)))
    return data


def run(params: dict, data: str = "lasa", timings=TIMINGS, methods=METHODS, n_samples: int = N_SAMPLES,
        stride: int = 1, design: str = "bank", progress: bool = True, duration_errors: bool = True) -> dict:
    """Every test movement of ``data``, per method and timing; see the module's description (a design with a
    ``learn(library, demos, stamps)`` learns from the library's training demos first).

    ``duration_errors`` False: the libraries without their learned duration error (the estimate's std alone).
    """
    timing_params, predictor_params = split_timing_parameters(params)
    per_method = method_parameters(predictor_params)
    sets = lasa_data(n_samples) if data == "lasa" else bag_data(stride)
    results = {}
    libraries = {}
    for library, tests, training in sets:
        if not duration_errors:
            library = library.replaced(duration_errors=None)
        libraries.update({name: [float(d), float(s)] for name, d, s in zip(library.names, *library.durations())})
        for method in methods:
            predictor = make_timed_predictor(method, library, **per_method[method], **timing_params)
            estimator, layer = DESIGNS[design] if method == "library" else (None, None)
            if layer is not None:
                predictor = layer(predictor.predictor, **predictor.timing)
            if estimator is not None:
                predictor.estimator = estimator(library, predictor.timing)
            if hasattr(predictor, "learn"):
                predictor.learn(library, *training)
            for timing in timings:
                for group, movements in tests.items():
                    rows = results.setdefault((method, timing, group), [])
                    for movement in movements:
                        predictor.configure(duration=library.duration if timing == "fixed" else 0.0)
                        scores = evaluate_in_time(predictor, movement.times, movement.values, FRACTIONS,
                                                  "true" if timing == "true" else "live")
                        rows.append({"movement": movement.name, **scores})
                        if progress:
                            print(f"\r{method} {timing} {group} {movement.name}   ", end="", file=sys.stderr)
    if progress:
        print(file=sys.stderr)
    return {"data": data, "library": libraries, "fractions": list(FRACTIONS),
            "groups": list(dict.fromkeys(key[2] for key in results)),
            "timing_parameters": {k: v for k, v in predictor.params.items() if k in TIMING_NAMES and k != "duration"},
            "results": {"/".join(key): rows for key, rows in results.items()}}


def layer_cost(n_dofs: int = 7, n_primitives: int = 5, n_basis: int = 25, horizon: int = 100, rate: float = 1000.0,
               seconds: float = 2.0, repeats: int = 5) -> dict:
    """Per-sample wall time (us, median and p99) of the compiled library update alone and fed through
    ``observe`` (default ``timing_interval``, and every sample scored), and of the compiled update at the worst
    phase with one phase and with a phase per primitive, interleaved in one process, over ``repeats``
    movements of ``seconds`` at ``rate`` Hz of a synthetic library (the bench's)."""
    import time

    from promp_predictor_ros.bench.core_timing import synthetic_library
    from promp_predictor_ros.core import make_predictor

    library, _, movement = synthetic_library(n_primitives, n_dofs, n_basis)
    times = np.arange(int(seconds * rate)) / rate
    values = np.ascontiguousarray(movement(times / library.duration))
    variants = {
        "update (known phase)": make_predictor("library", library, kernel="compiled", horizon=horizon),
        "observe": make_timed_predictor("library", library, kernel="compiled", horizon=horizon),
        "observe, every sample scored": make_timed_predictor("library", library, kernel="compiled", horizon=horizon,
                                                             timing_interval=0.0),
    }
    elapsed = {name: [] for name in variants}
    # the worst phase: past the last center (every center a via-point of Eq. 15), each primitive at its own
    # phase (the alignment of the blend in time runs) or all at one
    worst = 1.0 + times / times[-1] * 0.01
    own = np.linspace(1.0, 1.1, n_primitives)
    kernel = {"compiled update, worst phase, one phase": np.ones(n_primitives),
              "compiled update_phases, worst phase, a phase per primitive": own}
    kernel_predictor = make_predictor("library", library, kernel="compiled", horizon=horizon)
    elapsed.update({name: [] for name in kernel})
    time_prior = np.linspace(-3.0, 0.0, n_primitives)
    for _ in range(repeats):
        for name, predictor in variants.items():
            predictor.reset()
            feed = predictor.update if name.startswith("update") else predictor.observe
            argument = times / library.duration if name.startswith("update") else times
            for k in range(len(times)):
                start = time.perf_counter_ns()
                feed(argument[k], values[k])
                elapsed[name].append(time.perf_counter_ns() - start)
        for name, factors in kernel.items():
            kernel_predictor.reset()
            for k in range(len(times)):
                phases = worst[k] * factors
                start = time.perf_counter_ns()
                kernel_predictor.update_phases(phases, values[k], time_prior)
                elapsed[name].append(time.perf_counter_ns() - start)
    return {name: {"median_us": float(np.median(ns)) / 1e3, "p99_us": float(np.percentile(ns, 99)) / 1e3}
            for name, ns in elapsed.items()}


#: ``--cost-designs`` names of the kept design on a library without and with a learned duration error (8 % at
#: most; the second copy without checks the interleaving).
DURATION_ERROR_VARIANTS = {"no_errors": None, "learned_errors": np.linspace(0.0, 0.08, 11), "no_errors_again": None}


def design_cost(designs, n_dofs: int = 7, n_primitives: int = 5, n_basis: int = 25, horizon: int = 100,
                rate: float = 1000.0, seconds: float = 2.0, repeats: int = 5) -> dict:
    """CPU time of this thread per ``observe`` (us, median, mean and p99) of the compiled library method with each
    of ``designs`` (names of :data:`DESIGNS`), interleaved sample by sample over ``repeats`` movements of
    ``seconds`` at ``rate`` Hz of the bench's synthetic library, so that load from other processes falls on all
    alike (``time.thread_time_ns``: the time spent outside this thread is not counted)."""
    import time

    from promp_predictor_ros.bench.core_timing import synthetic_library

    library, _, movement = synthetic_library(n_primitives, n_dofs, n_basis)
    times = np.arange(int(seconds * rate)) / rate
    values = np.ascontiguousarray(movement(times / library.duration))
    predictors = {}
    for design in designs:
        if design in DURATION_ERROR_VARIANTS:                  # the kept design with or without a learned error
            errors = DURATION_ERROR_VARIANTS[design]
            used = library if errors is None else ProMPLibrary(library.primitives, library.basis,
                                                               duration_errors=errors)
            predictors[design] = make_timed_predictor("library", used, kernel="compiled", horizon=horizon)
            continue
        predictor = make_timed_predictor("library", library, kernel="compiled", horizon=horizon)
        estimator, layer = DESIGNS[design]
        if layer is not None:
            predictor = layer(predictor.predictor, **predictor.timing)
        if estimator is not None:
            predictor.estimator = estimator(library, predictor.timing)
        predictors[design] = predictor
    elapsed = {design: [] for design in designs}
    for _ in range(repeats):
        for predictor in predictors.values():
            predictor.reset()
        for k in range(len(times)):
            for design, predictor in predictors.items():
                start = time.thread_time_ns()
                predictor.observe(times[k], values[k])
                elapsed[design].append(time.thread_time_ns() - start)
    return {design: {"median_us": float(np.median(ns)) / 1e3, "mean_us": float(np.mean(ns)) / 1e3,
                     "p99_us": float(np.percentile(ns, 99)) / 1e3} for design, ns in elapsed.items()}


def _column(rows, name):
    return np.array([row[name] for row in rows])          # (movements, fractions)


def duration_z_rms(rows) -> list | None:
    """Per fraction, the RMS over the movements of (estimated - true duration) / its std (None: no std)."""
    if not all("duration_std" in row for row in rows):
        return None
    std = _column(rows, "duration_std")
    if not np.all(std > 0):
        return None
    z = (_column(rows, "duration") - np.array([row["true_duration"] for row in rows])[:, None]) / std
    return np.sqrt(np.mean(z ** 2, axis=0)).tolist()


def summary(report: dict) -> dict:
    """Per group and method: mean scores per timing, live/true ratios (geometric mean, worst), duration errors."""
    out = {}
    results = report["results"]
    for group in report["groups"]:
        for method in METHODS:
            def key(timing, method=method, group=group):
                return f"{method}/{timing}/{group}"
            if key("true") not in results:
                continue
            entry = {}
            for timing in TIMINGS:
                if key(timing) not in results:
                    continue
                rows = results[key(timing)]
                entry[timing] = {name: _column(rows, name).mean(axis=0).tolist() for name in ("mean_distance", "crps")}
                entry[timing]["coverage"] = np.mean([row["coverage"]["2"] for row in rows], axis=0).tolist()
                true_duration = np.array([row["true_duration"] for row in rows])[:, None]
                entry[timing]["duration_error"] = np.mean(np.abs(_column(rows, "duration") / true_duration - 1),
                                                          axis=0).tolist()
                entry[timing]["duration_z_rms"] = duration_z_rms(rows)
            for timing in ("live", "fixed"):
                if key(timing) not in results:
                    continue
                rows, true_rows = results[key(timing)], results[key("true")]
                live, true = _column(rows, "mean_distance"), _column(true_rows, "mean_distance")
                ratio = live / true
                worst = np.argmax(ratio, axis=0)
                columns = np.arange(ratio.shape[1])
                true_durations = np.array([row["true_duration"] for row in rows])[:, None]
                duration_error = _column(rows, "duration") / true_durations - 1
                entry[f"{timing}_ratio"] = {
                    "geometric_mean": np.exp(np.log(ratio).mean(axis=0)).tolist(),
                    "of_means": (live.mean(axis=0) / true.mean(axis=0)).tolist(),
                    "worst": ratio.max(axis=0).tolist(),
                    "worst_movement": [rows[i]["movement"] for i in worst],
                    # the worst movement's own errors: its true-phase error against the group's median
                    "worst_true": true[worst, columns].tolist(), "worst_live": live[worst, columns].tolist(),
                    "median_true": np.median(true, axis=0).tolist(),
                    "worst_duration_error": duration_error[worst, columns].tolist()}
            out[f"{group}/{method}"] = entry
    return out


def table(report: dict) -> str:
    """The summary as text."""
    lines = [f"library: {', '.join(f'{n} {d:.2f}±{s:.2f} s' for n, (d, s) in report['library'].items())}",
             "timing: " + ", ".join(
                 f"{k}={v:g}" for k, v in report["timing_parameters"].items()), ""]
    fmt = " / ".join(["{:.3g}"] * len(report["fractions"]))
    for name, entry in summary(report).items():
        lines.append(f"== {name}")
        for timing in TIMINGS:
            if timing in entry:
                e = entry[timing]
                z = "" if e["duration_z_rms"] is None else f"  dur z rms {fmt.format(*e['duration_z_rms'])}"
                lines.append(f"  {timing:<6} dist {fmt.format(*e['mean_distance'])}  cov2 {fmt.format(*e['coverage'])}"
                             f"  crps {fmt.format(*e['crps'])}  |dur err| {fmt.format(*e['duration_error'])}{z}")
        for timing in ("live", "fixed"):
            if f"{timing}_ratio" in entry:
                r = entry[f"{timing}_ratio"]
                lines.append(f"  {timing}/true ratio: geomean {fmt.format(*r['geometric_mean'])}  of the means "
                             f"{fmt.format(*r['of_means'])}  worst {fmt.format(*r['worst'])} "
                             f"({', '.join(r['worst_movement'])})")
                lines.append(f"    the worst: true {fmt.format(*r['worst_true'])} (group median "
                             f"{fmt.format(*r['median_true'])}), {timing} {fmt.format(*r['worst_live'])}, "
                             f"duration error {' / '.join(f'{100 * e:+.1f}' for e in r['worst_duration_error'])} %")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--params", help="YAML mapping of predictor and timing parameters")
    parser.add_argument("--json", help="write the per-movement results here (outside the repository)")
    parser.add_argument("--data", choices=DATASETS, default="lasa",
                        help="lasa (recorded stamps) or the bundled test bags (library movements at 1x, 0.7x and "
                             "1.4x, novel ones at 1x)")
    parser.add_argument("--samples", type=int, default=N_SAMPLES, help=f"LASA: samples per demo (default {N_SAMPLES})")
    parser.add_argument("--stride", type=int, default=1, help="bags: keep every stride-th sample (default 1)")
    parser.add_argument("--design", choices=tuple(DESIGNS), default="bank",
                        help="library method's duration estimator: bank (kept) or one of scripts/timing_designs.py")
    parser.add_argument("--timings", default=",".join(TIMINGS), help="comma-separated subset of true,live,fixed")
    parser.add_argument("--methods", default=",".join(METHODS), help="comma-separated subset of library,baseline")
    parser.add_argument("--duration-errors", choices=("on", "off"), default="on",
                        help="off: the libraries without their learned duration error (the estimate's std alone)")
    parser.add_argument("--cost", action="store_true",
                        help="instead: the per-update cost of observe at D=7, N=5, M=25, T=100, 1 kHz")
    parser.add_argument("--cost-designs", help="instead: comma-separated designs whose observe CPU time per sample "
                        "is measured interleaved (e.g. bank,local_rate; no_errors,learned_errors,no_errors_again: "
                        "the kept design without and with a learned duration error)")
    args = parser.parse_args(argv)
    if args.cost_designs:
        for name, stats in design_cost(args.cost_designs.split(",")).items():
            print(f"{name:<20} CPU median {stats['median_us']:7.1f} us   mean {stats['mean_us']:7.1f} us   "
                  f"p99 {stats['p99_us']:7.1f} us")
        return 0
    if args.cost:
        for name, stats in layer_cost().items():
            print(f"{name:<32} median {stats['median_us']:7.1f} us   p99 {stats['p99_us']:7.1f} us")
        return 0
    params = load_params_file(args.params, predictor_only=False) if args.params else {}
    report = run(params, data=args.data, timings=tuple(args.timings.split(",")),
                 methods=tuple(args.methods.split(",")), n_samples=args.samples, stride=args.stride,
                 design=args.design, duration_errors=args.duration_errors == "on")
    print(table(report))
    if args.json:
        Path(args.json).write_text(json.dumps({**report, "summary": summary(report)}, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
