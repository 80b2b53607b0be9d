#!/usr/bin/env python3
"""How the library method's defaults were chosen: a seeded random search, and its check.

The score of a parameter set is, over four groups of trajectories, the mean
log ratio of the library method's mean distance to the baseline's at 25, 50
and 75 % observed:

* ``paper_novel`` (Tr2-Tr8 of ``paper_setup(0)``) and ``lasa_novel`` (the
  even-numbered demos of the LASA shapes not in the library) count as they are;
* ``paper_in_library`` (Tr1) and ``lasa_in_library`` (held-out demos of the
  library shapes) count 0.3 x the log ratio plus 2 x its excess over log 1.3,
  so staying close to the baseline there matters more than beating it.

Lower is better; the baseline scores 0. ``--check`` scores one parameter set on
the tuning groups and on data the search never sees (``paper_setup`` seeds 1
and 2, the odd-numbered novel LASA demos).

Run (about 15 min for 200 draws on one core)::

    .venv/bin/python scripts/tune_defaults.py search --draws 200 --seed 12
    .venv/bin/python scripts/tune_defaults.py search --draws 200 --seed 11 --as-printed
    .venv/bin/python scripts/tune_defaults.py check            # the package defaults
    .venv/bin/python scripts/tune_defaults.py check --params config/paper_as_written.yaml
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from promp_predictor_ros import lasa
from promp_predictor_ros.cli_support import load_params_file
from promp_predictor_ros.core import ProMPLibrary, make_predictor
from promp_predictor_ros.core.evaluation import evaluate_trajectory
from promp_predictor_ros.experiments import paper_setup

FRACTIONS = (0.25, 0.5, 0.75)
IN_LIBRARY_TOLERANCE = np.log(1.3)


def paper_cases(seed: int) -> list:
    library, trajectories = paper_setup(seed)
    return [("paper_in_library" if name == "Tr1" else "paper_novel", name, library, values, None)
            for name, values in trajectories.items()]


def lasa_cases(novel_demos: slice) -> list:
    dataset = lasa.load_lasa()
    shapes = {shape: lasa.load_shape(dataset, shape) for shape in (*lasa.LIBRARY_SHAPES, *lasa.NOVEL_SHAPES)}
    train = lasa.TRAIN_DEMOS
    library = ProMPLibrary.train({s: [d.positions for d in shapes[s][:train]] for s in lasa.LIBRARY_SHAPES},
                                 n_basis=25, dof_names=lasa.DOF_NAMES,
                                 timestamps={s: [d.times for d in shapes[s][:train]] for s in lasa.LIBRARY_SHAPES})
    tests = [("lasa_in_library", d) for s in lasa.LIBRARY_SHAPES for d in shapes[s][train:]]
    tests += [("lasa_novel", d) for s in lasa.NOVEL_SHAPES for d in shapes[s][novel_demos]]
    return [(group, f"{d.shape}#{d.index}", library, d.positions,
             (d.times - d.times[0]) / (d.times[-1] - d.times[0])) for group, d in tests]


def group_errors(cases: list, method: str, params: dict) -> dict:
    """Mean distance at each fraction, averaged over each group's trajectories."""
    predictors, errors = {}, {}
    for group, _, library, values, phase in cases:
        if id(library) not in predictors:
            predictors[id(library)] = make_predictor(method, library, **params)
        result = evaluate_trajectory(predictors[id(library)], values, FRACTIONS, phase=phase)
        errors.setdefault(group, []).append(result["mean_distance"])
    return {group: np.mean(rows, axis=0) for group, rows in errors.items()}


def score(library_errors: dict, baseline_errors: dict) -> float:
    total = 0.0
    for group, errors in library_errors.items():
        log_ratio = np.log(errors / baseline_errors[group])
        if "novel" in group:
            total += log_ratio.mean()
        else:
            total += 0.3 * log_ratio.mean() + 2.0 * np.maximum(log_ratio - IN_LIBRARY_TOLERANCE, 0.0).mean()
    return float(total)


def draw(rng, as_printed: bool) -> dict:
    params = {
        "forgetting_factor": float(rng.choice([0.8, 0.9, 0.95, 0.98, 0.99, 1.0])),
        "fit_forgetting_factor": float(rng.choice([0.5, 0.7, 0.8, 0.9, 0.95, 0.98, 0.99])),
        "approach_decay": float(10 ** rng.uniform(-0.5, 2)),
        "continuity_weight": float(10 ** rng.uniform(-1, 2)),
        "scale_penalty": float(10 ** rng.uniform(-3.5, 0.5)),
        "noise_base": float(10 ** rng.uniform(-2.5, -0.5)),
        "noise_growth": float(10 ** rng.uniform(0, 2)),
        "target_noise": float(10 ** rng.uniform(-2.5, 0)),
    }
    if as_printed:
        params.update(scale_prior_std=1e3, shift_prior_std=1e3, scale_penalty_target=0.0)
    else:
        params.update(scale_prior_std=float(10 ** rng.uniform(-1.3, 1)),
                      shift_prior_std=float(10 ** rng.uniform(-1.5, 1)), scale_penalty_target=1.0)
    return params


def table(library_errors: dict, baseline_errors: dict) -> str:
    return "\n".join(f"  {group:<18} library {np.round(errors, 3)}  baseline {np.round(baseline_errors[group], 3)}"
                     for group, errors in library_errors.items())


def cmd_search(args) -> int:
    cases = paper_cases(0) + lasa_cases(slice(0, None, 2))
    baseline = group_errors(cases, "baseline", {})
    rng = np.random.default_rng(args.seed)
    results = []
    for i in range(args.draws):
        params = draw(rng, args.as_printed)
        errors = group_errors(cases, "library", params)
        results.append((score(errors, baseline), params, errors))
        if (i + 1) % 20 == 0:
            best = min(results, key=lambda r: r[0])
            print(f"draw {i + 1}: best score {best[0]:.3f}", file=sys.stderr, flush=True)
    results.sort(key=lambda r: r[0])
    for value, params, errors in results[:args.top]:
        print(f"score {value:.3f}  {json.dumps({k: round(v, 4) for k, v in params.items()})}")
        print(table(errors, baseline))
    return 0


def cmd_check(args) -> int:
    params = load_params_file(args.params, predictor_only=True) if args.params else {}
    library_params = {k: v for k, v in params.items() if k not in ("observation_noise", "horizon")}
    for label, cases in (("tuning groups", paper_cases(0) + lasa_cases(slice(0, None, 2))),
                         ("unseen: paper_setup(1)", paper_cases(1)),
                         ("unseen: paper_setup(2)", paper_cases(2)),
                         ("unseen: odd novel LASA demos", [c for c in lasa_cases(slice(1, None, 2))
                                                           if c[0] == "lasa_novel"])):
        baseline = group_errors(cases, "baseline", {})
        errors = group_errors(cases, "library", library_params)
        print(f"{label}: score {score(errors, baseline):.3f}")
        print(table(errors, baseline))
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    search = commands.add_parser("search", help="random search; prints the best parameter sets")
    search.add_argument("--draws", type=int, default=200)
    search.add_argument("--seed", type=int, default=12)
    search.add_argument("--top", type=int, default=5)
    search.add_argument("--as-printed", action="store_true",
                        help="the method as the paper prints it (scale penalty toward 0, uniform prior)")
    search.set_defaults(func=cmd_search)
    check = commands.add_parser("check", help="score one parameter set, also on data the search never sees")
    check.add_argument("--params", help="YAML mapping of library-method parameters (default: the package's)")
    check.set_defaults(func=cmd_check)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
