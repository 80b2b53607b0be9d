"""Bounds on live timing: what the observed part of a movement says about its duration (docs/timing.md).

    .venv/bin/python scripts/timing_bounds.py --json out/live.json [--data lasa|bags] [--limit 1.5]
    .venv/bin/python scripts/timing_bounds.py --data bags --spread wave

``--json``: a ``live_timing_benchmark.py --json`` report of the same data. For every movement of a group
whose live/true ratio at a fraction exceeds ``--limit`` (the worst of each group and fraction at least), the
library method is fed with the duration fixed to each T of a grid around the truth (every sample at phase
t / T: a uniform time scaling known from the start), and printed:

* the **tolerance**: the durations T for which the error over the remainder is within ``--limit`` times
  the true-phase error (T = the true duration gives ratio 1), as % of the true duration;
* the **hindsight fit** T*: the uniform time scaling that best explains the *observed* samples, a full
  least-squares fit of every primitive's mean at phase min(t / T, 1) with the best affine map per DoF
  (y_d ~ a_d mu_nd + b_d, each DoF in units of its range; no prior), over a fine grid of T per primitive;
  its primitive, its error (% of the true duration) and the ratio of the remainder's error with the
  duration fixed to T* (the causal oracle);
* the **observed part's support for the truth**: the fit's residual at the true duration over its residual
  at T* (how much worse the truth explains what was seen), and the range of the durations T of any
  primitive whose residual is within ``--slack`` (10 %) of the best, with the lowest ratio of any T of the
  ratio grid in that range.

``--spread NAME``: for each demonstration of primitive NAME in the demo bags, and each of its test
movements, the hindsight fit of its first 25 / 50 / 75 % (the library trained without that demo for the
demos), against the true duration: the sd and RMS of log(T* / T_true) (what the observed part leaves
unknown), with the best primitive and with NAME's own, next to the sd of log T_true across the movements
(the demos' own spread).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from live_timing_benchmark import ROOT, bag_data, lasa_data

from promp_predictor_ros.core import ProMPLibrary
from promp_predictor_ros.core.evaluation import observed_index
from promp_predictor_ros.core.timed_evaluation import evaluate_in_time
from promp_predictor_ros.core.timing import make_timed_predictor

#: The durations of the ratio grid, relative to the true duration.
RATIO_GRID = np.geomspace(1 / 1.33, 1.33, 41)
#: The durations of the hindsight fit, relative to each primitive's mean duration.
FIT_GRID = np.geomspace(0.4, 2.5, 400)


def hindsight_fits(library: ProMPLibrary, times, values, grid=FIT_GRID) -> dict:
    """Per primitive, (durations (G,), residuals (G,)): per duration T of ``grid`` x its mean duration, the
    least-squares residual of y_d ~ a_d mu_nd(min(t / T, 1)) + b_d of ``values`` (k, D) at ``times`` (k,),
    summed over the DoFs in units of their range."""
    scale = library.data_scale()
    y = np.asarray(values, dtype=float) / scale
    fits = {}
    for primitive in library.primitives:
        durations = primitive.duration * grid
        residuals = np.empty(len(durations))
        for i, duration in enumerate(durations):
            mean, _ = primitive.trajectory(library.basis, np.minimum(times / duration, 1.0))
            residuals[i] = affine_residual(mean / scale, y)
        fits[primitive.name] = (durations, residuals)
    return fits


def affine_residual(m, y) -> float:
    """Sum over the DoFs of the residual of the least-squares fit y_d ~ a_d m_d + b_d (m, y: (k, D))."""
    mc, yc = m - m.mean(axis=0), y - y.mean(axis=0)
    smm, smy, syy = (mc * mc).sum(axis=0), (mc * yc).sum(axis=0), (yc * yc).sum(axis=0)
    return float(np.sum(syy - np.where(smm > 0, smy * smy / np.maximum(smm, 1e-300), 0.0)))


def remainder_error(predictor, times, values, fraction, duration) -> float:
    """The library method's mean error over the remainder with the duration fixed to ``duration``."""
    predictor.configure(duration=float(duration))
    return evaluate_in_time(predictor, times, values, [fraction], "live")["mean_distance"][0]


def bounds(report: dict, data: str, limit: float, slack: float) -> list[dict]:
    """Per offending (group, movement, fraction) of ``report``: tolerance, hindsight fit and its ratio."""
    sets = lasa_data() if data == "lasa" else bag_data()
    rows = []
    fractions = report["fractions"]
    for library, tests, _ in sets:
        predictor = make_timed_predictor("library", library)
        for group, movements in tests.items():
            live, true = (report["results"].get(f"library/{timing}/{group}") for timing in ("live", "true"))
            if live is None or true is None:
                continue
            by_name = {m.name: m for m in movements}
            for j, fraction in enumerate(fractions):
                ratios = [(lr["mean_distance"][j] / tr["mean_distance"][j], lr["movement"])
                          for lr, tr in zip(live, true)]
                worst = max(ratios)
                for ratio, name in sorted(r for r in ratios if r[0] > limit or r == worst)[::-1]:
                    if name not in by_name:
                        continue
                    movement = by_name[name]
                    rows.append(movement_bound(predictor, library, group, movement, fraction, ratio, limit, slack))
                    print(f"\r{group} {name} {fraction}     ", end="", file=sys.stderr)
    print(file=sys.stderr)
    return rows


def movement_bound(predictor, library, group, movement, fraction, live_ratio, limit, slack) -> dict:
    times, values = movement.times - movement.times[0], movement.values
    truth = float(times[-1])
    k = observed_index(len(times), fraction)
    true_error = remainder_error(predictor, times, values, fraction, truth)
    grid_ratio = np.array([remainder_error(predictor, times, values, fraction, truth * r) / true_error
                           for r in RATIO_GRID])
    inside = RATIO_GRID[grid_ratio <= limit]
    fits = hindsight_fits(library, times[:k + 1], values[:k + 1])
    name = min(fits, key=lambda n: fits[n][1].min())
    durations, residuals = fits[name]
    best = int(np.argmin(residuals))
    fitted = float(durations[best])
    own = library[name]
    true_residual = affine_residual(own.trajectory(library.basis, np.minimum(times[:k + 1] / truth, 1.0))[0]
                                    / library.data_scale(), values[:k + 1] / library.data_scale())
    # every duration of any primitive whose fit is within the slack of the best
    plausible = np.concatenate([d[r <= residuals[best] * (1 + slack)] for d, r in fits.values()])
    in_plausible = (RATIO_GRID * truth >= plausible.min()) & (RATIO_GRID * truth <= plausible.max())
    return {"group": group, "movement": movement.name, "fraction": fraction, "live_ratio": live_ratio,
            "true_error": true_error,
            "tolerance": [float(inside.min() - 1), float(inside.max() - 1)] if inside.size else None,
            "fit_primitive": name, "fit_error": fitted / truth - 1,
            "fit_ratio": remainder_error(predictor, times, values, fraction, fitted) / true_error,
            "truth_residual": true_residual / residuals[best],
            "plausible": [float(plausible.min() / truth - 1), float(plausible.max() / truth - 1)],
            "plausible_best_ratio": float(grid_ratio[in_plausible].min()) if in_plausible.any() else None}


def spread(name: str, fractions=(0.25, 0.5, 0.75)) -> dict:
    """The hindsight fit of primitive ``name``'s demos (left out of the library) and test movements."""
    from live_timing_benchmark import BAGS

    from promp_predictor_ros.bagtools import demos_from_bag, movements_from_bag

    out = {}
    for demos_bag, test_bag, topic in BAGS:
        demos, stamps, names = demos_from_bag(ROOT / "bags" / demos_bag, topic, marker_topic="/movement_markers")
        if name not in demos:
            continue
        cases = []
        for i in range(len(demos[name])):
            kept = {**demos, name: [d for j, d in enumerate(demos[name]) if j != i]}
            kept_stamps = {**stamps, name: [t for j, t in enumerate(stamps[name]) if j != i]}
            library = ProMPLibrary.train(kept, n_basis=25, timestamps=kept_stamps, dof_names=names)
            cases.append(("demo", library, stamps[name][i], demos[name][i]))
        library = ProMPLibrary.train(demos, n_basis=25, timestamps=stamps, dof_names=names)
        movements, _ = movements_from_bag(ROOT / "bags" / test_bag, topic, marker_topic="/movement_markers",
                                          dof_names=names)
        cases += [("test", library, m.stamps, m.values) for m in movements if m.primitive == name]
        for kind in ("demo", "test"):
            chosen = [c for c in cases if c[0] == kind]
            true = np.array([c[2][-1] - c[2][0] for c in chosen])
            entry = {"n": len(chosen), "sd_log_true": float(np.std(np.log(true), ddof=1))}
            for fraction in fractions:
                errors, own_errors, hits = [], [], 0
                for (_, library, times, values), duration in zip(chosen, true):
                    times = np.asarray(times, dtype=float) - times[0]
                    k = observed_index(len(times), fraction)
                    fits = hindsight_fits(library, times[:k + 1], values[:k + 1])
                    primitive = min(fits, key=lambda n: fits[n][1].min())
                    hits += primitive == name
                    for (durations, residuals), filed in ((fits[primitive], errors), (fits[name], own_errors)):
                        filed.append(np.log(durations[np.argmin(residuals)] / duration))
                entry[str(fraction)] = {"sd_log_fit_error": float(np.std(errors, ddof=1)),
                                        "rms_log_fit_error": float(np.sqrt(np.mean(np.square(errors)))),
                                        "right_primitive": hits / len(chosen),
                                        "own_primitive_log_fit_errors": [float(e) for e in own_errors],
                                        "own_primitive_sd_log_fit_error": float(np.std(own_errors, ddof=1)),
                                        "own_primitive_rms_log_fit_error":
                                            float(np.sqrt(np.mean(np.square(own_errors))))}
            out[kind] = entry
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", help="a live_timing_benchmark.py --json report of --data (library, true and live)")
    parser.add_argument("--data", choices=("lasa", "bags"), default="lasa")
    parser.add_argument("--limit", type=float, default=1.5, help="the live/true ratio to meet (default 1.5)")
    parser.add_argument("--slack", type=float, default=0.1,
                        help="residual above the best fit's still taken as consistent with the observed part")
    parser.add_argument("--spread", metavar="NAME", help="instead: the hindsight fit's spread for primitive NAME")
    args = parser.parse_args(argv)
    if args.spread:
        print(json.dumps(spread(args.spread), indent=1))
        return 0
    if not args.json:
        parser.error("--json is needed (or --spread)")
    report = json.loads(open(args.json).read())
    print("group movement fraction | live ratio | tolerance (% of T) | fit: primitive, error %, ratio | "
          "truth residual / best | consistent T (%), best ratio there")
    for row in bounds(report, args.data, args.limit, args.slack):
        tol = "none" if row["tolerance"] is None else "{:+.1f} / {:+.1f}".format(*(100 * t for t in row["tolerance"]))
        best = "-" if row["plausible_best_ratio"] is None else f"{row['plausible_best_ratio']:.2f}"
        print(f"{row['group']} {row['movement']} {row['fraction']:g} | {row['live_ratio']:.2f} | {tol} | "
              f"{row['fit_primitive']}, {100 * row['fit_error']:+.1f}, {row['fit_ratio']:.2f} | "
              f"{row['truth_residual']:.2f} | {100 * row['plausible'][0]:+.1f} / {100 * row['plausible'][1]:+.1f}, "
              f"{best}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
