#!/usr/bin/env python3
"""How the library method's defaults were chosen: a seeded random search, and its check.

The score of a parameter set is, over six groups of trajectories, the mean
log ratio of the library method's mean distance to the baseline's at 25, 50
and 75 % observed, plus the worst group:

* ``paper_novel`` (Tr2-Tr8 of ``paper_setup(0)``), ``lasa_novel`` (the
  even-numbered demos of the LASA shapes not in the library) and
  ``synthetic_novel`` (the novel cases of ``benchmark synthetic --split tune``,
  SYNTHETIC_CASES per group) count as they are;
* ``paper_in_library`` (Tr1), ``lasa_in_library`` (held-out demos of the
  library shapes) and ``synthetic_in_library`` count 0.3 x the log ratio plus
  2 x its excess over log 1.3, so staying close to the baseline there matters
  more than beating it;
* the worst group: the highest mean over fractions of a group's geometric-mean
  log ratio, plus the share of all trajectories more than 1.5x worse than the
  baseline at 75 % observed (the issue's limit), each counted once more;
* the fit: on each tuning library's first primitive scaled and shifted
  (``synthetic.fit_convergence``), the mean excess over FIT_TOLERANCE of the
  errors |u - u*| / u* and |v - v*| / range at 50 % observed (mean over DoFs).

Lower is better; the baseline scores 0. ``check`` scores one parameter set on
the tuning groups and on data the search never sees (``paper_setup`` seeds 1
and 2, the odd-numbered novel LASA demos, ``benchmark synthetic --split
held-out``).

Run (about 30 s per draw on one core)::

    .venv/bin/python scripts/tune_defaults.py search --draws 200 --seed 12
    .venv/bin/python scripts/tune_defaults.py search --draws 200 --seed 11 --as-printed
    .venv/bin/python scripts/tune_defaults.py check            # the package defaults
    .venv/bin/python scripts/tune_defaults.py check --params config/paper_as_written.yaml
    .venv/bin/python scripts/tune_defaults.py check --params config/heavy_tailed_prior.yaml --per-case
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys

import numpy as np

from promp_predictor_ros import lasa, synthetic
from promp_predictor_ros.cli_support import load_params_file
from promp_predictor_ros.core import ProMPLibrary, make_predictor
from promp_predictor_ros.core.evaluation import evaluate_trajectory, observed_index
from promp_predictor_ros.core.parameters import PARAMETERS, Method
from promp_predictor_ros.experiments import paper_setup

FRACTIONS = (0.25, 0.5, 0.75)
IN_LIBRARY_TOLERANCE = np.log(1.3)
#: Cases per library and transform of ``benchmark synthetic`` in the score.
SYNTHETIC_CASES = 2
#: A trajectory this many times worse than the baseline at 75 % observed counts against the score.
RATIO_LIMIT = 1.5
#: Errors of the fitted u_n, v_n at 50 % observed up to this much are free (the issue's target).
FIT_TOLERANCE = 0.1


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


def synthetic_cases(split: str) -> list:
    cases = []
    for name, library in synthetic.split_libraries(split).items():
        for case in synthetic.build_cases(split, name, library, SYNTHETIC_CASES):
            in_library = case.transform.family in synthetic.IN_LIBRARY_FAMILIES
            cases.append(("synthetic_in_library" if in_library else "synthetic_novel", case.name, library,
                          case.values, None))
    return cases


def tuning_cases() -> list:
    return paper_cases(0) + lasa_cases(slice(0, None, 2)) + synthetic_cases(synthetic.Split.TUNE)


def case_errors(cases: list, method: str, params: dict) -> dict:
    """Mean distance at each fraction of every trajectory, by group: group -> (trajectories, fractions)."""
    predictors, errors = {}, {}
    for group, _, library, values, phase in cases:
        if id(library) not in predictors:
            predictors[id(library)] = make_predictor(method, library, **params)
        result = evaluate_trajectory(predictors[id(library)], values, FRACTIONS, phase=phase)
        errors.setdefault(group, []).append(result["mean_distance"])
    return {group: np.array(rows) for group, rows in errors.items()}


def fit_errors(params: dict, split: str = synthetic.Split.TUNE) -> np.ndarray:
    """|u - u*| / u* and |v - v*| / range at 50 % observed (mean over DoFs) of every convergence case, (cases, 2)."""
    errors = []
    index = observed_index(synthetic.N_SAMPLES, 0.5)
    for library in synthetic.split_libraries(split).values():
        for case in synthetic.fit_convergence(library, params=params)["cases"]:
            errors.append([np.mean(np.abs(case["u"][index] - case["scale"])) / case["scale"],
                           np.mean(np.abs(case["v_of_range"][index] - case["shift_of_range"]))])
    return np.array(errors)


def fit_score(errors: np.ndarray) -> float:
    return float(np.maximum(errors - FIT_TOLERANCE, 0.0).sum(axis=1).mean())


def score(library_errors: dict, baseline_errors: dict) -> float:
    """The mean term of every group, plus the worst group's geometric-mean log ratio and the share over the limit."""
    total, worst_group, over_limit, count = 0.0, -np.inf, 0, 0
    for group, errors in library_errors.items():
        log_ratio = np.log(errors.mean(axis=0) / baseline_errors[group].mean(axis=0))
        if "novel" in group:
            total += log_ratio.mean()
        else:
            total += 0.3 * log_ratio.mean() + 2.0 * np.maximum(log_ratio - IN_LIBRARY_TOLERANCE, 0.0).mean()
        case_log_ratios = np.log(errors / baseline_errors[group])
        worst_group = max(worst_group, case_log_ratios.mean(axis=0).mean())
        over_limit += int((case_log_ratios[:, -1] > np.log(RATIO_LIMIT)).sum())
        count += len(errors)
    return float(total + worst_group + over_limit / count)


def draw(rng, as_printed: bool) -> dict:
    params = {
        "forgetting_factor": float(rng.choice([0.8, 0.9, 0.95, 0.98, 0.99, 1.0])),
        "fit_forgetting_factor": float(rng.choice([0.5, 0.7, 0.8, 0.9, 0.95, 0.98, 0.99])),
        "approach_decay": float(10 ** rng.uniform(-0.5, 2)),
        "continuity_weight": float(10 ** rng.uniform(-1, 2)),
        "scale_penalty": float(10 ** rng.uniform(-4, -0.5)),
        "noise_base": float(10 ** rng.uniform(-2.5, -0.5)),
        "noise_growth": float(10 ** rng.uniform(0, 2)),
        "target_noise": float(10 ** rng.uniform(-2.5, 0)),
    }
    if as_printed:
        params.update(scale_prior_std=1e3, shift_prior_std=1e3, scale_penalty_target=0.0, fit_prior_weight=0.0)
    else:
        params.update(scale_prior_std=float(10 ** rng.uniform(-1.3, 1)),
                      shift_prior_std=float(10 ** rng.uniform(-1.5, 1)), scale_penalty_target=1.0,
                      fit_prior_weight=float(10 ** rng.uniform(-2.5, 0.5)),
                      fit_scale_prior_std=float(10 ** rng.uniform(-0.7, 0.3)),
                      fit_shift_prior_std=float(10 ** rng.uniform(-1.5, 0.3)),
                      fit_prior_dof=float(10 ** rng.uniform(-0.5, 2)))
    return params


def draw_around(rng, start: dict, spread: float) -> dict:
    """``start`` with every number multiplied by e^N(0, spread^2) (a forgetting factor f: 1 - f), kept in range."""
    specs = {spec.name: spec for spec in PARAMETERS[Method.LIBRARY]}
    params = {}
    for name, value in start.items():
        spec = specs[name]
        if name.endswith("forgetting_factor"):
            value = 1.0 - (1.0 - value) * np.exp(rng.normal(0.0, spread))
        elif value > 0 and name != "scale_penalty_target":
            value = value * np.exp(rng.normal(0.0, spread))
        params[name] = float(np.clip(value, spec.low, spec.high))
    return params


def fit_table(errors: np.ndarray) -> str:
    return (f"  fit at 50 %: |u - u*| / u* mean {errors[:, 0].mean():.3f} max {errors[:, 0].max():.3f}; "
            f"|v - v*| / range mean {errors[:, 1].mean():.3f} max {errors[:, 1].max():.3f}; "
            f"within {FIT_TOLERANCE:g}: {int((errors.max(axis=1) <= FIT_TOLERANCE).sum())}/{len(errors)}; "
            f"fit score {fit_score(errors):.3f}")


def table(library_errors: dict, baseline_errors: dict) -> str:
    """Per group: the mean errors, the geometric-mean ratio and the worst trajectory's ratio per fraction."""
    lines = []
    for group, errors in library_errors.items():
        ratios = errors / baseline_errors[group]
        lines.append(f"  {group:<21} library {np.round(errors.mean(axis=0), 3)}  baseline "
                     f"{np.round(baseline_errors[group].mean(axis=0), 3)}  geo. mean ratio "
                     f"{np.round(np.exp(np.log(ratios).mean(axis=0)), 2)}  worst {np.round(ratios.max(axis=0), 2)}"
                     f"  over {RATIO_LIMIT} at 75 %: {int((ratios[:, -1] > RATIO_LIMIT).sum())}/{len(ratios)}")
    return "\n".join(lines)


def case_table(cases: list, library_errors: dict, baseline_errors: dict) -> str:
    """Every trajectory's ratio library / baseline at each fraction, in the order of ``cases``."""
    names = {}
    for group, name, *_ in cases:
        names.setdefault(group, []).append(name)
    return "\n".join(f"    {group:<21} {name:<32} ratio {np.round(errors / baseline_errors[group][i], 2)}"
                     for group, errors_of_group in library_errors.items()
                     for i, (name, errors) in enumerate(zip(names[group], errors_of_group)))


def cmd_search(args) -> int:
    cases = tuning_cases()
    baseline = case_errors(cases, "baseline", {})
    rng = np.random.default_rng(args.seed)
    start = load_params_file(args.around, predictor_only=True) if args.around else None
    results = []
    for i in range(args.draws):
        params = draw(rng, args.as_printed) if start is None else draw_around(rng, start, args.spread)
        errors = case_errors(cases, "library", params)
        results.append((score(errors, baseline) + fit_score(fit_errors(params)), params, errors))
        if (i + 1) % 5 == 0:
            best = min(results, key=lambda r: r[0])
            print(f"draw {i + 1}: best score {best[0]:.3f}", file=sys.stderr, flush=True)
    results.sort(key=lambda r: r[0])
    for value, params, errors in results[:args.top]:
        print(f"score {value:.3f}  {json.dumps({k: round(v, 4) for k, v in params.items()})}")
        print(table(errors, baseline))
        print(fit_table(fit_errors(params)))
    return 0


def cmd_check(args) -> int:
    params = load_params_file(args.params, predictor_only=True) if args.params else {}
    library_params = {k: v for k, v in params.items() if k not in ("observation_noise", "horizon")}
    for label, cases in (("tuning groups", tuning_cases()),
                         ("unseen: paper_setup(1)", paper_cases(1)),
                         ("unseen: paper_setup(2)", paper_cases(2)),
                         ("unseen: odd novel LASA demos", [c for c in lasa_cases(slice(1, None, 2))
                                                           if c[0] == "lasa_novel"]),
                         ("unseen: benchmark synthetic --split held-out", synthetic_cases(synthetic.Split.HELD_OUT))):
        baseline = case_errors(cases, "baseline", {})
        errors = case_errors(cases, "library", library_params)
        print(f"{label}: score {score(errors, baseline):.3f}")
        print(table(errors, baseline))
        if args.per_case:
            print(case_table(cases, errors, baseline))
    for label, split in (("tuning", synthetic.Split.TUNE), ("unseen", synthetic.Split.HELD_OUT)):
        print(f"{label}: fit of the scaled and shifted first primitives ({split} libraries)")
        print(fit_table(fit_errors(library_params, split)))
    return 0


#: The oracle's grid (``oracle``): Eq. 5's forgetting factor and Eq. 15's via-point noise sqrt(r1) and growth r2.
ORACLE_GRID = {"forgetting_factor": (0.6, 0.75, 0.9, 0.95, 0.99, 1.0),
               "noise_base": (0.001, 0.0025, 0.005, 0.01, 0.02, 0.04, 0.08),
               "noise_growth": (0.0, 1.0, 3.0, 10.0, 30.0)}
#: The oracle's scale and shift: pinned at the truth (1, 0) by a prior of no width, or fitted by Eq. 8 (defaults).
ORACLE_FITS = {"pinned": dict(fit_prior_weight=1e6, fit_scale_prior_std=1e-3, fit_shift_prior_std=1e-3),
               "fitted": {}}


def oracle_ratios(split: str) -> dict:
    """The library method told the primitive of every in-library case of ``benchmark synthetic --split``.

    Each case is predicted from a library of its own primitive alone (Eqs. 9-12 have nothing to choose), with u, v
    pinned at the truth or fitted, at every point of ORACLE_GRID; the baseline as the benchmark runs it (the whole
    library). Returns (fit, grid point) -> the geometric-mean ratio library / baseline at FRACTIONS, and the baseline's
    own ratio with the primitive told (its conditioning on the true primitive) under ``("baseline", "told")``.
    """
    cases = []
    for name, library in synthetic.split_libraries(split).items():
        for case in synthetic.build_cases(split, name, library):
            if case.transform.family in synthetic.IN_LIBRARY_FAMILIES:
                single = ProMPLibrary([library.primitives[case.primitive]], library.basis)
                cases.append((library, single, case.values))
    baseline = np.array([evaluate_trajectory(make_predictor("baseline", library), values, FRACTIONS)["mean_distance"]
                         for library, _, values in cases])
    told = np.array([evaluate_trajectory(make_predictor("baseline", single), values, FRACTIONS)["mean_distance"]
                     for _, single, values in cases])
    ratios = {("baseline", "told"): np.exp(np.log(told / baseline).mean(axis=0))}
    names = list(ORACLE_GRID)
    for fit, fit_params in ORACLE_FITS.items():
        for point in itertools.product(*ORACLE_GRID.values()):
            params = {**fit_params, **dict(zip(names, point))}
            errors = np.array([evaluate_trajectory(make_predictor("library", single, **params), values,
                                                   FRACTIONS)["mean_distance"] for _, single, values in cases])
            ratios[fit, point] = np.exp(np.log(errors / baseline).mean(axis=0))
    return ratios


def cmd_oracle(args) -> int:
    ratios = oracle_ratios(args.split)
    told = ratios.pop(("baseline", "told"))
    print(f"in-library cases of benchmark synthetic --split {args.split}: geometric-mean ratio to the baseline at "
          f"{', '.join(f'{f:.0%}' for f in FRACTIONS)} observed")
    print(f"  the baseline told the primitive: {np.round(told, 3)}")
    for fit in ORACLE_FITS:
        own = {point: ratio for (kind, point), ratio in ratios.items() if kind == fit}
        best = np.min(list(own.values()), axis=0)
        print(f"  library method told the primitive, u, v {fit}: the lowest over the grid at each fraction "
              f"{np.round(best, 3)}")
        for i, fraction in enumerate(FRACTIONS):
            point = min(own, key=lambda p: own[p][i])
            print(f"    best at {fraction:.0%}: {dict(zip(ORACLE_GRID, point))} -> {np.round(own[point], 3)}")
        point = min(own, key=lambda p: own[p].max())
        print(f"    one setting for every fraction, the lowest worst fraction: {dict(zip(ORACLE_GRID, point))} -> "
              f"{np.round(own[point], 3)}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    search = commands.add_parser("search", help="random search; prints the best parameter sets")
    search.add_argument("--draws", type=int, default=200)
    search.add_argument("--seed", type=int, default=12)
    search.add_argument("--top", type=int, default=5)
    search.add_argument("--around", help="YAML mapping of library-method parameters: draw around these instead")
    search.add_argument("--spread", type=float, default=0.3,
                        help="with --around: standard deviation of the log of each parameter's factor")
    search.add_argument("--as-printed", action="store_true",
                        help="the method as the paper prints it (scale penalty toward 0, uniform prior)")
    search.set_defaults(func=cmd_search)
    check = commands.add_parser("check", help="score one parameter set, also on data the search never sees")
    check.add_argument("--params", help="YAML mapping of library-method parameters (default: the package's)")
    check.add_argument("--per-case", action="store_true", help="also every trajectory's ratio at each fraction")
    check.set_defaults(func=cmd_check)
    oracle = commands.add_parser("oracle", help="a bound on the in-library synthetic cases: the library method "
                                 "told the primitive, over a grid of Eq. 5's and Eq. 15's settings")
    oracle.add_argument("--split", choices=tuple(synthetic.Split), default=synthetic.Split.HELD_OUT)
    oracle.set_defaults(func=cmd_oracle)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
