"""``promp-predictor bench``: every measurement of a run, its targets, its tables and its JSON.

What a run measures, on synthetic libraries trained with
:meth:`ProMPLibrary.train` on random smooth demonstrations:

1. the latency of one ``update`` of the library method (its default kernel,
   and at the target sizes also its numpy code) and of the baseline (median,
   p99) for every D, N, M of the grid, at several sample counts k into a
   movement: a 2 s movement sampled at 1 kHz (k = 2000 at phase 1); for the
   library method also over whole movements, to phase ``1 + overrun`` as the
   node runs them, in phase bins; and the library method at one phase reached
   after k samples, which tells the samples seen from the centers reached
   (:mod:`.core_timing`);
2. the same step done with ``movement_primitives`` 0.9.1 (condition on the
   latest observation, then the mean and variance over the horizon), D = 7,
   M = 25 (:mod:`.peer`);
3. the ``promp_predictor`` node end to end at 1 kHz (:mod:`.node_harness`);
4. the FLOPs of one library update, counted from the matrix sizes, and the
   time the same FLOPs take as dense numpy matmuls here (:mod:`.flops`).

It prints tables with PASS/FAIL against the targets and can write everything
as JSON. The verdicts inform; the command exits 0 whatever they are.
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..cli_support import write_text_atomically
from ..core import parameter_defaults
from ..core.predictors import resolve_kernel
from .core_timing import (
    movement_samples,
    synthetic_library,
    time_baseline,
    time_library,
    time_library_at_phase,
    time_library_live,
)
from .flops import flop_report
from .machine import machine_info
from .node_harness import default_domain_id, measure_node
from .peer import time_peer, train_peer
from .settings import MOVEMENT_DURATION, SAMPLE_RATE, BenchSettings

#: ROS domain ids Fast DDS can map to ports.
MAX_DOMAIN_ID = 232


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
    for d in settings.dofs:
        for n in settings.primitives:
            for m in settings.basis_sizes:
                library, _, movement = synthetic_library(n, d, m, seed)
                phases, values = movement_samples(movement, settings.movement_samples, settings.overrun_samples)
                kernels = [kernel] + (["numpy"] if (d, n, m) == settings.target and kernel != "numpy" else [])
                rows = []
                for row_kernel in kernels:
                    progress(f"D={d} N={n} M={m}: library, {row_kernel} kernel ...")
                    rows.append(("library", row_kernel, time_library(library, phases, values, settings, row_kernel)))
                progress(f"D={d} N={n} M={m}: baseline ...")
                rows.append(("baseline", "numpy", {"checkpoints": time_baseline(library, phases, values, settings)}))
                for method, row_kernel, latency in rows:
                    results["latency"].append({"method": method, "kernel": row_kernel, "n_dofs": d,
                                               "n_primitives": n, "n_basis": m, "horizon": settings.horizon,
                                               **latency})
    d, n, m = settings.target
    library, demos, movement = synthetic_library(n, d, m, seed)
    progress(f"D={d} N={n} M={m}: library at phase {settings.flat_phase:g} after k samples ...")
    results["library_at_phase"] = {"phase": settings.flat_phase, "kernel": kernel, "n_dofs": d, "n_primitives": n,
                                   "n_basis": m,
                                   "checkpoints": time_library_at_phase(library, movement, settings, kernel)}
    progress(f"D={d} N={n} M={m}: library fed by time (the node's predictor) ...")
    live_phases, live_values = movement_samples(movement, settings.movement_samples, settings.overrun_samples)
    results["library_live"] = {"kernel": kernel, "n_dofs": d, "n_primitives": n, "n_basis": m,
                               **time_library_live(library, live_phases, live_values, settings, kernel)}
    phases, values = movement_samples(movement, settings.movement_samples)
    progress(f"movement_primitives D={d} M={m} ...")
    peer = train_peer(demos["primitive0"], m)
    observation_variance = (parameter_defaults("library")["observation_noise"] * library.data_scale()) ** 2
    results["movement_primitives"] = {"version": _version("movement_primitives"), "n_dofs": d, "n_basis": m,
                                      "horizon": settings.horizon,
                                      "latency": time_peer(peer, phases, values, observation_variance, settings)}
    progress("FLOPs ...")
    target_row = _row(results, "library", kernel, d, n, m)
    results["flops"] = flop_report(d, n, m, settings.horizon,
                                   _worst_bin(target_row, "median_us")["median_us"] if target_row else None)
    if settings.node_seconds > 0:
        progress(f"node at 1 kHz for {settings.node_seconds:g} s ...")
        with tempfile.TemporaryDirectory(prefix="promp_bench_") as folder:
            path = Path(folder) / "library.npz"
            library.save(path)
            samples_per_movement = SAMPLE_RATE * MOVEMENT_DURATION
            node_values = movement(np.arange(int(samples_per_movement * (1.0 + settings.overrun)))
                                   / samples_per_movement)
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


def _row(results: dict, method: str, kernel: str, d: int, n: int, m: int) -> dict | None:
    """The latency row of ``method`` with ``kernel`` at D, N, M (None if the run has none)."""
    for row in results["latency"]:
        if (row["method"], row["kernel"], row["n_dofs"], row["n_primitives"], row["n_basis"]) == (
                method, kernel, d, n, m):
            return row
    return None


def _checkpoints(stats_by_k: dict) -> dict:
    """Latency stats by checkpoint with int keys (JSON turns them into strings)."""
    return {int(k): stats for k, stats in stats_by_k.items()}


def _worst_bin(row: dict, key: str) -> dict:
    """The phase bin of a library row with the largest ``key`` (``median_us`` or ``p99_us``)."""
    return max(row["phase_bins"], key=lambda phase_bin: phase_bin[key])


def _bin_label(phase_bin: dict) -> str:
    return f"({phase_bin['phase_from']:.2g}, {phase_bin['phase_to']:.2g}]"


# ----------------------------------------------------------------------- targets
def evaluate_targets(results: dict, settings: BenchSettings) -> list:
    """PASS/FAIL of each target (left out where the run did not measure it).

    The library method's cost must not depend on the samples seen (at one
    phase, the median after the last checkpoint's k samples within 1.1x of
    that after the first's), and the worst phase bin of a movement must be
    within the per-update budget (median <= 200 us, p99 <= 500 us), at the
    target sizes.
    """
    d, n, m = settings.target
    library = _row(results, "library", results["library_kernel"], d, n, m)
    baseline = _row(results, "baseline", "numpy", d, n, m)
    first, last, half = settings.checkpoints[0], settings.checkpoints[-1], settings.half_checkpoint
    targets = []

    def add(name, measured, limit, unit, digits=0, at_least=False, missing="not measured"):
        passed = measured is not None and (measured >= limit if at_least else measured <= limit)
        targets.append({"target": name, "value": missing if measured is None else f"{measured:.{digits}f}{unit}",
                        "limit": f"{'>=' if at_least else '<='} {limit:g}{unit}", "measured": measured,
                        "bound": limit, "passed": bool(passed)})

    at_phase = results.get("library_at_phase")
    if at_phase:
        cells = _checkpoints(at_phase["checkpoints"])
        ratio = cells[last]["median_us"] / cells[first]["median_us"]
        add(f"library flat in samples seen: at phase {at_phase['phase']:g}, median after k={last} / "
            f"after k={first} (D={d} N={n} M={m})", ratio, 1.1, "x", digits=2)
    if library:
        worst_median, worst_p99 = _worst_bin(library, "median_us"), _worst_bin(library, "p99_us")
        movements = f"D={d} N={n} M={m}; movements to phase {1 + settings.overrun:g}"
        add(f"library median in its worst phase bin, {_bin_label(worst_median)} ({movements})",
            worst_median["median_us"], 200, " us")
        add(f"library p99 in its worst phase bin, {_bin_label(worst_p99)}", worst_p99["p99_us"], 500, " us")
        peer = results.get("movement_primitives")
        if peer:
            peer_median = float(np.median([s["median_us"] for s in peer["latency"].values()]))
            add("speed-up over movement_primitives (its median / the worst bin's)",
                peer_median / worst_median["median_us"], 30, "x", digits=1, at_least=True)
        library_at = _checkpoints(library["checkpoints"])
        baseline_at = _checkpoints(baseline["checkpoints"]) if baseline else {}
        if half in baseline_at and half in library_at:
            add(f"baseline / library at k={half}", baseline_at[half]["median_us"] / library_at[half]["median_us"],
                10, "x", digits=1, at_least=True)
    live = results.get("library_live")
    if live:
        worst_median, worst_p99 = _worst_bin(live, "median_us"), _worst_bin(live, "p99_us")
        add(f"library fed by time (the node's predictor) median in its worst phase bin, {_bin_label(worst_median)}",
            worst_median["median_us"], 200, " us")
        add(f"library fed by time p99 in its worst phase bin, {_bin_label(worst_p99)}", worst_p99["p99_us"], 500,
            " us")
    node = results.get("node")
    if node and "error" not in node:
        add("node samples dropped at 1 kHz", node["dropped"], 0, "")
        # Over every message: stamp to receipt here, which bounds stamp to publish from above, when every
        # prediction came back in order; else the worst per-second p99 the node reported.
        if node["order_matched"]:
            add(f"node stamp-to-publish p99 (<= stamp-to-receipt p99 of all {node['sent']})",
                node["latency_mean"]["p99_us"] / 1e3, 5, " ms", digits=2)
        else:
            add("node stamp-to-publish p99 (worst second)", node["stamp_to_publish"]["worst_p99_ms"], 5, " ms",
                digits=2, missing="no prediction published")
    return targets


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
                  f"k samples into a {settings.movement_samples}-sample movement; worst phase bin of movements "
                  f"to phase {1 + settings.overrun:g}: the worst median / the worst p99)",
              f"{'method':<18}{'D':>3}{'N':>4}{'M':>4}" + "".join(f"{'k=' + str(k):>18}" for k in ks)
              + f"{'worst phase bin':>18}"]

    def cell(median, p99):
        return f"{median:>9.0f} /{p99:>7.0f}"

    def cells(checkpoints):
        checkpoints = _checkpoints(checkpoints)
        return "".join(cell(checkpoints[k]["median_us"], checkpoints[k]["p99_us"]) for k in ks)

    for row in results["latency"]:
        label = row["method"] if row["method"] == "baseline" else f"library ({row['kernel']})"
        worst = (cell(_worst_bin(row, "median_us")["median_us"], _worst_bin(row, "p99_us")["p99_us"])
                 if "phase_bins" in row else f"{'-':>18}")
        lines.append(f"{label:<18}{row['n_dofs']:>3}{row['n_primitives']:>4}{row['n_basis']:>4}"
                     f"{cells(row['checkpoints'])}{worst}")
    peer = results.get("movement_primitives")
    if peer:
        lines.append(f"{'mp 0.9.1':<18}{peer['n_dofs']:>3}{'-':>4}{peer['n_basis']:>4}{cells(peer['latency'])}")
    d, n, m = settings.target
    target_rows = [row for row in results["latency"] if row["method"] == "library"
                   and (row["n_dofs"], row["n_primitives"], row["n_basis"]) == (d, n, m)]
    if target_rows:
        lines += ["", f"library per phase bin (D={d} N={n} M={m}; every update of {settings.repetitions} "
                      f"movements to phase {1 + settings.overrun:g}), median / p99 in us:",
                  f"{'phase':<18}" + "".join(f"{row['kernel']:>18}" for row in target_rows)]
        for index, phase_bin in enumerate(target_rows[0]["phase_bins"]):
            lines.append(f"{_bin_label(phase_bin):<18}" + "".join(
                cell(row["phase_bins"][index]["median_us"], row["phase_bins"][index]["p99_us"])
                for row in target_rows))
    live = results.get("library_live")
    if live:
        lines += ["", f"library ({live['kernel']}) fed by time as the node feeds it (observe: duration estimated, a "
                      f"phase per primitive, calibrated bands; D={live['n_dofs']} N={live['n_primitives']} "
                      f"M={live['n_basis']}), median / p99 in us per phase bin, wall clock and the process's CPU "
                      "time (well below the wall clock: other processes took the core):",
                  f"{'phase':<18}{'wall':>18}{'CPU':>18}"]
        lines += [f"{_bin_label(phase_bin):<18}{cell(phase_bin['median_us'], phase_bin['p99_us'])}"
                  f"{cell(phase_bin['cpu_median_us'], phase_bin['cpu_p99_us'])}"
                  for phase_bin in live["phase_bins"]]
    at_phase = results.get("library_at_phase")
    if at_phase:
        lines += ["", f"library ({at_phase['kernel']}) at phase {at_phase['phase']:g}, reached after k samples "
                      "(the same centers reached at every k):",
                  f"{'':<18}{at_phase['n_dofs']:>3}{at_phase['n_primitives']:>4}{at_phase['n_basis']:>4}"
                  f"{cells(at_phase['checkpoints'])}"]
    flops = results["flops"]
    lines += ["", f"FLOPs of one library update (D={flops['n_dofs']} N={flops['n_primitives']} M={flops['n_basis']} "
                  f"T={flops['horizon']}, K={flops['via_points']} via-points):"]
    lines += [f"  {name:<56}{count:>12,d}" for name, count in flops["flops"].items()]
    for name, rate in flops["dense_gflops"].items():
        lines.append(f"  dense matmul {name}: {rate:.1f} GFLOP/s -> the update's FLOPs in "
                     f"{flops['dense_time_us'][name]:.1f} us")
    if "measured_median_us" in flops:
        lines.append(f"  measured {flops['measured_median_us']:.0f} us per update (the worst phase bin's median) = "
                     f"{flops['achieved_gflops']:.2f} GFLOP/s, "
                     + ", ".join(f"{x:.0f}x the {name} time" for name, x in flops["slowdown_vs_dense"].items()))
    node = results.get("node")
    if node:
        lines.append("")
        lines += _node_lines(node)
    lines += ["", "targets (informational):"]
    for target in results["targets"]:
        verdict = "PASS" if target["passed"] else "FAIL"
        lines.append(f"  {verdict}  {target['target']}: {target['value']} (target {target['limit']})")
    return "\n".join(lines)


def _node_lines(node: dict) -> list:
    """The report's lines on the node run."""
    if "error" in node:
        return [f"node: not measured: {node['error']}"]
    lines = [f"node at {node['rate_hz']:.0f} Hz for {node['seconds']:g} s: sent {node['sent']}, "
             f"node received {node['received_by_node']}, processed {node['processed']}, "
             f"dropped {node['dropped']}; predictions received {node['predictions_received']}"]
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
    return lines


# --------------------------------------------------------------------------- CLI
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
        write_json(out, results)
        print(f"wrote {out}")
    return 0


def write_json(path: Path, results: dict) -> None:
    """Write ``results`` to ``path`` as JSON atomically (:func:`~..cli_support.write_text_atomically`)."""
    write_text_atomically(path, json.dumps(results, indent=2, default=_json_default))


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def register(subparsers) -> None:
    """Add ``promp-predictor bench``."""
    bench = subparsers.add_parser(
        "bench", help="time the predictors, movement_primitives and the node at 1 kHz against the real-time "
                      "targets",
        description="Per-update latency of both methods over a grid of D, N, M at several k and, for the "
                    "library method, per phase bin of whole movements and at one phase after k samples; the "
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
