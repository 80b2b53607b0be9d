"""``promp-predictor train`` and ``evaluate``: make a library from demonstrations, score a predictor on it.

Both run on the core alone; ``train --bag`` also needs the bag tools (:mod:`promp_predictor_ros.bagtools`,
no rclpy).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from .cli_support import (
    UsageError,
    check_npz_archive,
    import_command_module,
    load_params_file,
    parse_fractions,
    warn,
    write_json_atomically,
)
from .core import METHODS, ProMPLibrary, make_predictor
from .core.calibration import with_calibration_spreads
from .core.datasets import STAMPS_SUFFIX, load_demos, load_trajectories
from .core.evaluation import band_table_text, evaluate_trajectory, summarize_scores
from .core.library import MAX_N_BASIS, MAX_WEIGHTS
from .core.parameters import TOOL_DEFAULTS, method_parameters
from .core.timed_evaluation import Timing, evaluate_in_time
from .core.timing import TimedPredictor, split_timing_parameters, with_duration_errors
from .session import CHOICES, NUMERIC_PARAMETERS

#: What train's DEMOS and evaluate's TRAJECTORIES hold: the two .npz layouts side by side.
DEMOS_HELP = (".npz whose keys are <primitive>/<demo> (e.g. reach/0, reach/1), or a folder of "
              "<primitive>/<demo>.csv files; unlike evaluate's flat keys, the key names the primitive")
TRAJECTORIES_HELP = (".npz whose every key is one test trajectory (T,) or (T, D), flat keys such as 'test1', and "
                     "optionally its time stamps in s, shape (T,), under '<key>/t' (e.g. test1/t); unlike train's "
                     "<primitive>/<demo> keys, no primitive is named. Or a .csv file (one trajectory) or a folder "
                     "of them, with a header row and an optional first column t of stamps")


def _demos_from_bag(args):
    """Demonstrations, stamps and DoF names from ``--bag``; says on stderr how many movements it found."""
    bagtools = import_command_module("bagtools")
    found = bagtools.split_bag(args.bag, args.topic, marker_topic=args.marker_topic, rest_time=args.rest_time,
                               rest_speed=args.rest_speed, primitive=args.primitive)
    count = len(found.movements)
    movements = f"{count} movement{'s' if count != 1 else ''}"
    if found.rest_split is None:
        print(f"train: {movements} marked on {args.marker_topic}", file=sys.stderr)
    else:
        print(f"train: {movements} on {found.topic} between {found.rest_split.description}", file=sys.stderr)
        for topic, marked in found.marked.items():
            if marked != count:
                warn(f"{topic} marks {marked} movements, the split at rests found {count}: train with "
                     f"--marker-topic {topic} to use the markers, or set --rest-speed / --rest-time")
        if count == 1:
            warn("1 movement between rests: if the bag holds several, set --rest-speed above the speed of its "
                 "rests or lower --rest-time")
    demos, stamps = bagtools.group_demos(found.movements)
    return demos, stamps, found.dof_names


def _check_library_size(n_basis: int, demos) -> None:
    """A UsageError, before training, when a library of ``n_basis`` per DoF of ``demos`` could not be saved."""
    if not 2 <= n_basis <= MAX_N_BASIS:
        raise UsageError(f"--n-basis must be from 2 to {MAX_N_BASIS} (a library file's limit), got {n_basis}")
    first = np.asarray(next(iter(next(iter(demos.values())))))
    n_dofs = 1 if first.ndim == 1 else first.shape[1]
    if n_dofs * n_basis > MAX_WEIGHTS:
        raise UsageError(f"--n-basis {n_basis} x {n_dofs} DoFs is {n_dofs * n_basis} weights per primitive, a "
                         f"library file holds at most {MAX_WEIGHTS}: use --n-basis {max(2, MAX_WEIGHTS // n_dofs)} "
                         "or fewer")


def cmd_train(args) -> int:
    """``promp-predictor train``: from a demonstrations file or folder, or from a bag."""
    if (args.demos is None) == (args.bag is None):
        raise UsageError("train: give either DEMOS or --bag BAG --topic TOPIC")
    if args.bag is not None:
        demos, stamps, dof_names = _demos_from_bag(args)
    else:
        check_npz_archive(args.demos)
        demos, stamps, dof_names = load_demos(args.demos)
    _check_library_size(args.n_basis, demos)
    library = ProMPLibrary.train(demos, n_basis=args.n_basis, timestamps=stamps, dof_names=dof_names)
    if not args.no_calibration_spread:
        library = with_calibration_spreads(with_duration_errors(library, demos, stamps), demos, stamps)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    library.save(out)
    for primitive in library.primitives:
        if primitive.n_demos == 1:
            warn(f"primitive '{primitive.name}' has 1 demonstration: its covariance is only the regularization, "
                 "so its band does not say how the movement varies; train it from several")
    counts = ", ".join(f"{p.name} ({p.n_demos} demos, {p.duration:.3g} s)" for p in library.primitives)
    print(f"wrote {out}: {len(library)} primitives x {library.n_dofs} DoFs, "
          f"{library.basis.n_basis} basis functions: {counts}")
    return 0


#: The band columns of evaluate's table; in live timing also the estimated duration.
EVALUATE_BAND_COLUMNS = ("cov1", "cov2", "cov3", "width", "crps")


def cmd_evaluate(args) -> int:
    """``promp-predictor evaluate``: errors and band metrics of one method at observed fractions, a table (and JSON)."""
    check_npz_archive(args.library)
    check_npz_archive(args.trajectories)
    library = ProMPLibrary.load(args.library)
    trajectories, stamps = load_trajectories(args.trajectories)
    fractions = parse_fractions(args.fractions)
    timing = Timing(args.timing)
    params = load_params_file(args.params, predictor_only=True) if args.params else {}
    timing_params, predictor_params = split_timing_parameters(params)
    predictor = make_predictor(args.method, library,
                               **method_parameters({**TOOL_DEFAULTS, **predictor_params})[args.method])
    timed = TimedPredictor(predictor, **timing_params)
    for key, values in trajectories.items():
        if values.shape[1] != library.n_dofs:
            raise UsageError(f"trajectory '{key}' has {values.shape[1]} DoFs, the library has "
                             f"{library.n_dofs} ({', '.join(library.dof_names)})")
    unstamped = [key for key in trajectories if key not in stamps]
    if timing == Timing.LIVE and unstamped:
        raise UsageError(f"--timing live needs time stamps: trajectory '{unstamped[0]}' has none (a key "
                         f"'{unstamped[0]}{STAMPS_SUFFIX}' of shape (T,) in the .npz, or a first CSV column t)")
    results = {}
    for key, values in trajectories.items():
        if key in stamps:
            results[key] = evaluate_in_time(timed, stamps[key], values, fractions, timing)
        else:
            results[key] = evaluate_trajectory(predictor, values, fractions)
    calibration = predictor.params["calibration"]
    header = f"{'trajectory':<20}" + "".join(f"{'dist@' + format(f, 'g'):>12}{'mahal@' + format(f, 'g'):>12}"
                                            for f in fractions)
    print(f"method: {args.method}, calibration {'on' if calibration else 'off'}, timing {timing}")
    print(header)
    for key, scores in results.items():
        print(f"{key:<20}" + "".join(f"{d:>12.4f}{m:>12.4f}"
                                     for d, m in zip(scores["mean_distance"], scores["mahalanobis"])))
    mean_distance = np.mean([s["mean_distance"] for s in results.values()], axis=0)
    print(f"{'mean':<20}" + "".join(f"{d:>12.4f}{'':>12}" for d in mean_distance))
    columns = EVALUATE_BAND_COLUMNS + (("dur",) if timing == Timing.LIVE else ())
    print("\nthe band: fraction of the remainder within ±1/2/3 sd (cov1/2/3), mean ±2 sd half-width (width), CRPS "
          "(data units; lower is better)" + (", estimated duration in s (dur)" if timing == Timing.LIVE else ""))
    entries = [(key, args.method, scores) for key, scores in results.items()]
    entries.append(("mean", args.method, summarize_scores(list(results.values()))))
    print(band_table_text(entries, fractions, columns=columns))
    if timing == Timing.LIVE:
        print("true durations (s): " + ", ".join(f"{key} {scores['true_duration']:.3g}"
                                                 for key, scores in results.items()))
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomically(out, {"method": args.method, "fractions": fractions, "calibration": calibration,
                                    "timing": str(timing), "stamped": sorted(stamps),
                                    "parameters": dict(timed.params if stamps else predictor.params),
                                    "trajectories": results})
        print(f"wrote {out}")
    return 0


def register(subparsers) -> None:
    """Add the ``train`` and ``evaluate`` subcommands."""
    rest_time = NUMERIC_PARAMETERS["rest_time"].default
    train = subparsers.add_parser("train", help="train a library from demonstrations",
                                  description=f"Train a library of ProMPs. DEMOS: {DEMOS_HELP}.")
    train.add_argument("demos", nargs="?", help=DEMOS_HELP)
    train.add_argument("--out", required=True, help="library file to write (.npz or .yaml)")
    train.add_argument("--n-basis", type=int, default=25, help="basis functions per DoF (default 25)")
    train.add_argument("--no-calibration-spread", action="store_true",
                       help="do not learn the leave-one-demo-out spread of the bands (each demo of a primitive "
                            "with 3 or more left out and predicted; docs/calibration.md); the calibrated band "
                            "then starts from the raw one")
    train.add_argument("--bag", help="train from a rosbag2 folder or .mcap file instead")
    train.add_argument("--topic", help="JointState or PointStamped topic of the bag (default: its only one)")
    train.add_argument("--marker-topic", help="std_msgs/String topic naming each movement's primitive; "
                                              "without it movements are split at rests")
    train.add_argument("--primitive", default="movement",
                       help="primitive name for all movements split at rests (default 'movement')")
    train.add_argument("--rest-time", type=float, default=rest_time,
                       help=f"seconds of rest that end a movement (default {rest_time:g}, the node's rest_time)")
    train.add_argument("--rest-speed", type=float,
                       help="speed (norm over the DoFs, units/s) at or below which the body rests (default: the "
                            "node's start_speed, raised when the bag's noise floor, the fastest step within its "
                            "stillest --rest-time seconds, is near it)")
    train.set_defaults(func=cmd_train)

    evaluate = subparsers.add_parser("evaluate", help="score a predictor on test trajectories",
                                     description=f"Feed each test trajectory sample by sample and print the "
                                                 f"errors and band metrics of the prediction made at each observed "
                                                 f"fraction, over the true remainder (in time when the trajectory "
                                                 f"has stamps). TRAJECTORIES: {TRAJECTORIES_HELP}.")
    evaluate.add_argument("trajectories", help=TRAJECTORIES_HELP)
    evaluate.add_argument("--library", required=True, help="library file (.npz or .yaml), as train writes")
    evaluate.add_argument("--method", required=True, choices=METHODS,
                          help="; ".join(f"'{name}': {meaning}" for name, meaning in CHOICES["method"].items()))
    evaluate.add_argument("--fractions", default="0.25,0.5,0.75",
                          help="comma-separated observed fractions in (0, 1) at which to score the prediction "
                               "(default 0.25,0.5,0.75)")
    evaluate.add_argument("--params", help="YAML mapping of predictor and timing parameters, or a ROS params file")
    evaluate.add_argument("--timing", choices=tuple(Timing), default=Timing.TRUE.value,
                          help="'true' (default): the phase from each trajectory's own duration (t / duration with "
                               "stamps, k/(T-1) without); 'live': fed by time with the duration estimated online "
                               "(observe), every trajectory needs stamps")
    evaluate.add_argument("--json", help="also write the errors to this JSON file")
    evaluate.set_defaults(func=cmd_evaluate)
