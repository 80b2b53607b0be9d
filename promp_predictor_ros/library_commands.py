"""``promp-predictor train`` and ``evaluate``: make a library from demonstrations, score a predictor on it.

Both run on the core alone; ``train --bag`` also needs the bag tools (:mod:`promp_predictor_ros.bagtools`,
no rclpy).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .cli_support import UsageError, import_command_module, load_params_file, parse_fractions, write_json_atomically
from .core import METHODS, ProMPLibrary, make_predictor
from .core.datasets import load_demos, load_trajectories
from .core.evaluation import band_table_text, evaluate_trajectory, summarize_scores
from .core.parameters import TOOL_DEFAULTS, method_parameters


def cmd_train(args) -> int:
    """``promp-predictor train``: from a demonstrations file or folder, or from a bag."""
    if (args.demos is None) == (args.bag is None):
        raise UsageError("train: give either DEMOS or --bag BAG --topic TOPIC")
    if args.bag is not None:
        bagtools = import_command_module("bagtools")
        demos, stamps, dof_names = bagtools.demos_from_bag(args.bag, args.topic, marker_topic=args.marker_topic,
                                                           rest_time=args.rest_time, rest_speed=args.rest_speed,
                                                           primitive=args.primitive)
    else:
        demos, stamps, dof_names = load_demos(args.demos)
    library = ProMPLibrary.train(demos, n_basis=args.n_basis, timestamps=stamps, dof_names=dof_names)
    out = Path(args.out)
    library.save(out)
    counts = ", ".join(f"{p.name} ({p.n_demos} demos, {p.duration:.3g} s)" for p in library.primitives)
    print(f"wrote {out}: {len(library)} primitives x {library.n_dofs} DoFs, "
          f"{library.basis.n_basis} basis functions: {counts}")
    return 0


def cmd_evaluate(args) -> int:
    """``promp-predictor evaluate``: errors and band metrics of one method at observed fractions, table and JSON."""
    library = ProMPLibrary.load(args.library)
    trajectories = load_trajectories(args.trajectories)
    fractions = parse_fractions(args.fractions)
    params = load_params_file(args.params, predictor_only=True) if args.params else {}
    predictor = make_predictor(args.method, library, **method_parameters({**TOOL_DEFAULTS, **params})[args.method])
    for key, values in trajectories.items():
        if values.shape[1] != library.n_dofs:
            raise UsageError(f"trajectory '{key}' has {values.shape[1]} DoFs, the library has "
                             f"{library.n_dofs} ({', '.join(library.dof_names)})")
    results = {}
    for key, values in trajectories.items():
        results[key] = evaluate_trajectory(predictor, values, fractions)
    calibration = predictor.params["calibration"]
    report = {"method": args.method, "fractions": fractions, "calibration": calibration,
              "parameters": dict(predictor.params), "trajectories": results}
    out = Path(args.json)
    write_json_atomically(out, report)
    header = f"{'trajectory':<20}" + "".join(f"{'dist@' + format(f, 'g'):>12}{'mahal@' + format(f, 'g'):>12}"
                                            for f in fractions)
    print(f"method: {args.method}, calibration {'on' if calibration else 'off'}")
    print(header)
    for key, scores in results.items():
        print(f"{key:<20}" + "".join(f"{d:>12.4f}{m:>12.4f}"
                                     for d, m in zip(scores["mean_distance"], scores["mahalanobis"])))
    mean_distance = np.mean([s["mean_distance"] for s in results.values()], axis=0)
    print(f"{'mean':<20}" + "".join(f"{d:>12.4f}{'':>12}" for d in mean_distance))
    print("\nthe band: fraction of the remainder within ±2 sd (cov2), CRPS (data units; lower is better)")
    entries = [(key, args.method, scores) for key, scores in results.items()]
    entries.append(("mean", args.method, summarize_scores(list(results.values()))))
    print(band_table_text(entries, fractions))
    print(f"wrote {out}")
    return 0


def register(subparsers) -> None:
    """Add the ``train`` and ``evaluate`` subcommands."""
    train = subparsers.add_parser("train", help="train a library from demonstrations")
    train.add_argument("demos", nargs="?", help=".npz with <primitive>/<demo> keys, or a folder "
                                                "of <primitive>/<demo>.csv files")
    train.add_argument("--out", required=True, help="library file to write (.npz or .yaml)")
    train.add_argument("--n-basis", type=int, default=25, help="basis functions per DoF (default 25)")
    train.add_argument("--bag", help="train from a rosbag2 folder or .mcap file instead")
    train.add_argument("--topic", help="JointState or PointStamped topic of the bag")
    train.add_argument("--marker-topic", help="std_msgs/String topic naming each movement's primitive; "
                                              "without it movements are split at rest gaps")
    train.add_argument("--primitive", default="movement",
                       help="primitive name for all movements split at rest gaps (default 'movement')")
    train.add_argument("--rest-time", type=float, default=0.3,
                       help="seconds of rest that end a movement (default 0.3)")
    train.add_argument("--rest-speed", type=float, default=1e-3,
                       help="speed below which the body is at rest, units/s (default 1e-3)")
    train.set_defaults(func=cmd_train)

    evaluate = subparsers.add_parser("evaluate", help="score a predictor on test trajectories")
    evaluate.add_argument("trajectories", help=".npz, each key a trajectory (T,) or (T, D)")
    evaluate.add_argument("--library", required=True)
    evaluate.add_argument("--method", required=True, choices=METHODS)
    evaluate.add_argument("--fractions", default="0.25,0.5,0.75")
    evaluate.add_argument("--params", help="YAML mapping of predictor parameters")
    evaluate.add_argument("--json", required=True, help="where to write the errors")
    evaluate.set_defaults(func=cmd_evaluate)
