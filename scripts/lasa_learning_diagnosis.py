#!/usr/bin/env python3
"""Why a primitive learnt from a few LASA executions is predicted worse live than the oracle (docs/learning.md).

For each novel shape and each rotation of the demo order (order o: demo (o + r) mod 7 in round r, as
``benchmark lasa --repeat --orders``), the primitive learnt from the executions before the scored one
(``ProMPLibrary.add_demonstration``, as ``learning: auto`` merges them) is put beside the library shapes
alone, and the scored execution is predicted with it and with the oracle (the shape trained from 5 of its
other demos), library method, error of the mean at 50 % observed, live and true phase. Without
calibration spreads: they scale the bands, never the mean. ``--variant`` changes the learnt primitive
(the candidates that were measured); ``--swaps`` puts single parts of the oracle's primitive into it
(order 0 only).

    .venv/bin/python scripts/lasa_learning_diagnosis.py --execution 4 --orders 7
    .venv/bin/python scripts/lasa_learning_diagnosis.py --execution 4 --orders 1 --swaps
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from promp_predictor_ros import lasa
from promp_predictor_ros.core import ProMPLibrary
from promp_predictor_ros.core.parameters import TOOL_DEFAULTS, method_parameters
from promp_predictor_ros.core.promp import regularized_covariance
from promp_predictor_ros.core.timed_evaluation import evaluate_in_time
from promp_predictor_ros.core.timing import make_timed_predictor

VARIANTS = ("plain", "duration-shrink", "covariance-shrink")
SWAPS = ("duration", "duration_std", "covariance", "mean", "primitive")
#: Pseudo-demonstrations of the shrinkage priors of the variants.
DURATION_PRIOR_DEMOS = 1.0
COVARIANCE_PRIOR_DEMOS = 2.0


def train(groups) -> ProMPLibrary:
    return ProMPLibrary.train({s: [d.positions for d in g] for s, g in groups.items()}, n_basis=25,
                              timestamps={s: [d.times for d in g] for s, g in groups.items()},
                              dof_names=lasa.DOF_NAMES)


def error_and_duration(library, demo, timing) -> tuple[float, float]:
    parameters = method_parameters(dict(TOOL_DEFAULTS))["library"]
    result = evaluate_in_time(make_timed_predictor("library", library, **parameters), demo.times, demo.positions,
                              (lasa.REPEAT_FRACTION,), timing)
    return result["mean_distance"][0], result["duration"][0]


def varied(base: ProMPLibrary, learnt, variant: str):
    """The learnt primitive as ``variant`` makes it."""
    n = learnt.n_demos
    if variant == "duration-shrink":
        # std^2 toward the library's pooled relative duration spread (rms of std/D over its primitives)
        durations, stds = base.durations()
        prior = np.sqrt(np.mean((stds / durations) ** 2)) * learnt.duration
        std = np.sqrt(((n - 1) * learnt.duration_std ** 2 + DURATION_PRIOR_DEMOS * prior ** 2)
                      / (n - 1 + DURATION_PRIOR_DEMOS))
        return replace(learnt, duration_std=float(std))
    if variant == "covariance-shrink" and n > 1:
        prior = base.one_demo_covariance(learnt.mean) / 2.0          # the pooled prior without its inflation
        scatter = learnt.statistics().weight_scatter
        return replace(learnt, covariance=regularized_covariance((scatter + COVARIANCE_PRIOR_DEMOS * prior)
                                                                 / (n - 1 + COVARIANCE_PRIOR_DEMOS)))
    return learnt


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--execution", type=int, default=4, help="the scored execution, 2 to 5 (default 4)")
    parser.add_argument("--orders", type=int, default=lasa.LASA_DEMOS, help="rotations of the demo order (1 to 7)")
    parser.add_argument("--variant", choices=VARIANTS, default="plain")
    parser.add_argument("--swaps", action="store_true", help="also the oracle's parts swapped in (order 0)")
    parser.add_argument("--library-shapes", default=",".join(lasa.LIBRARY_SHAPES))
    parser.add_argument("--novel-shapes", default=",".join(lasa.NOVEL_SHAPES))
    args = parser.parse_args()
    library_shapes, novel_shapes = args.library_shapes.split(","), args.novel_shapes.split(",")
    dataset = lasa.load_lasa()
    shapes = {s: lasa.load_shape(dataset, s) for s in (*library_shapes, *novel_shapes)}
    base_groups = {s: shapes[s][:lasa.TRAIN_DEMOS] for s in library_shapes}
    base = train(base_groups)
    k = args.execution
    totals = np.zeros(4)                                   # learnt live, oracle live, learnt true, oracle true
    for order in range(args.orders):
        sequence = [(order + r) % lasa.LASA_DEMOS for r in range(k)]
        rows = []
        for shape in novel_shapes:
            test = shapes[shape][sequence[-1]]
            grown = base
            for index in sequence[:-1]:
                grown = grown.add_demonstration(shape, shapes[shape][index].positions, shapes[shape][index].times)
            learnt = varied(base, grown[shape], args.variant)
            library = ProMPLibrary([*base.primitives, learnt], base.basis)
            others = [d for d in shapes[shape] if d.index != sequence[-1]][:5]
            oracle_library = train({**base_groups, shape: others})
            (live, estimate), (oracle_live, oracle_estimate) = (error_and_duration(lib, test, "live")
                                                                 for lib in (library, oracle_library))
            row = [live, oracle_live, *(error_and_duration(lib, test, "true")[0] for lib in (library, oracle_library))]
            rows.append(row)
            if args.swaps and order == 0:
                oracle = oracle_library[shape]
                print(f"{shape}: learnt duration {learnt.duration:.2f} +- {learnt.duration_std:.2f} s, oracle "
                      f"{oracle.duration:.2f} +- {oracle.duration_std:.2f} s, this demo "
                      f"{test.times[-1] - test.times[0]:.2f} s; covariance trace {np.trace(learnt.covariance):.0f} "
                      f"vs {np.trace(oracle.covariance):.0f}")
                for swap in SWAPS:
                    part = oracle if swap == "primitive" else replace(learnt, **{swap: getattr(oracle, swap)})
                    swapped, swapped_estimate = error_and_duration(ProMPLibrary([*base.primitives, part], base.basis),
                                                                   test, "live")
                    print(f"  oracle's {swap:<13} live {swapped:6.2f} mm (duration estimated {swapped_estimate:.2f} s)")
                for name, error, duration in (("learnt", live, estimate), ("oracle", oracle_live, oracle_estimate)):
                    print(f"  {name:<22} live {error:6.2f} mm (duration estimated {duration:.2f} s)")
        rows = np.array(rows)
        mean = rows.mean(axis=0)
        totals += mean
        print(f"order {order} (demos {' '.join(map(str, sequence))}), execution {k}: live {mean[0]:.2f} / "
              f"{mean[1]:.2f} mm = {mean[0] / mean[1]:.2f}, true {mean[2]:.2f} / {mean[3]:.2f} mm = "
              f"{mean[2] / mean[3]:.2f}; per shape live " + " ".join(f"{s} {r[0] / r[1]:.2f}" for s, r in
                                                                       zip(novel_shapes, rows)))
    print(f"{args.variant}, execution {k}, {args.orders} orders: learnt / oracle live {totals[0] / totals[1]:.3f}, "
          f"true {totals[2] / totals[3]:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
