"""The ``promp-predictor`` command line.

Every error a user can cause (a missing or corrupt file, NaN in the data,
mismatched DoFs, an unknown method or parameter) exits with status 2 and one
line on stderr.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

import numpy as np
import yaml

from .core import METHODS, PARAMETERS, LibraryFormatError, ProMPLibrary, make_predictor
from .core.datasets import DataError, load_demos, load_trajectories
from .core.evaluation import evaluate_trajectory
from .core.parameters import method_parameters


class UsageError(Exception):
    """An error in what the user asked for; printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise UsageError(message)


def _parse_fractions(text: str) -> list:
    try:
        fractions = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise UsageError(f"--fractions: expected comma-separated numbers, got {text!r}") from None
    if not fractions or any(not 0.0 < f < 1.0 for f in fractions):
        raise UsageError(f"--fractions: every fraction must be in (0, 1), got {text!r}")
    return fractions


def load_params_file(path, predictor_only: bool = False) -> dict:
    """Parameters from a YAML mapping, or from the ``ros__parameters`` of a ROS params file.

    With ``predictor_only``, the node's own parameters of a ROS params file (``library_path``,
    ``start_mode``, ...) are left out, so ``config/predictor.yaml`` serves the offline tools too;
    in a plain mapping every name must be a predictor parameter.
    """
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as stream:
            document = yaml.safe_load(stream) or {}
    except OSError as error:
        raise UsageError(f"--params: cannot read {path} ({error.strerror})") from None
    except yaml.YAMLError:
        raise UsageError(f"--params: {path} is not valid YAML") from None
    if isinstance(document, dict) and len(document) == 1:
        (only,) = document.values()
        if isinstance(only, dict) and "ros__parameters" in only:
            document = only["ros__parameters"]
            if predictor_only and isinstance(document, dict):
                names = {spec.name for specs in PARAMETERS.values() for spec in specs}
                document = {name: value for name, value in document.items() if name in names}
    if not isinstance(document, dict):
        raise UsageError(f"--params: {path} must hold a mapping of parameter names to values")
    return document


def _load_library(path) -> ProMPLibrary:
    return ProMPLibrary.load(path)


def cmd_train(args) -> int:
    if (args.demos is None) == (args.bag is None):
        raise UsageError("train: give either DEMOS or --bag BAG --topic TOPIC")
    if args.bag is not None:
        bagtools = import_subcommand_module("bagtools")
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
    library = _load_library(args.library)
    trajectories = load_trajectories(args.trajectories)
    fractions = _parse_fractions(args.fractions)
    params = load_params_file(args.params, predictor_only=True) if args.params else {}
    predictor = make_predictor(args.method, library, **method_parameters(params)[args.method])
    for key, values in trajectories.items():
        if values.shape[1] != library.n_dofs:
            raise UsageError(f"trajectory '{key}' has {values.shape[1]} DoFs, the library has "
                             f"{library.n_dofs} ({', '.join(library.dof_names)})")
    results = {}
    for key, values in trajectories.items():
        results[key] = evaluate_trajectory(predictor, values, fractions)
    report = {"method": args.method, "fractions": fractions, "trajectories": results}
    out = Path(args.json)
    out.write_text(json.dumps(report, indent=2))
    header = f"{'trajectory':<20}" + "".join(f"{'dist@' + format(f, 'g'):>12}{'mahal@' + format(f, 'g'):>12}"
                                            for f in fractions)
    print(f"method: {args.method}")
    print(header)
    for key, scores in results.items():
        print(f"{key:<20}" + "".join(f"{d:>12.4f}{m:>12.4f}"
                                     for d, m in zip(scores["mean_distance"], scores["mahalanobis"])))
    mean_distance = np.mean([s["mean_distance"] for s in results.values()], axis=0)
    print(f"{'mean':<20}" + "".join(f"{d:>12.4f}{'':>12}" for d in mean_distance))
    print(f"wrote {out}")
    return 0


#: Subcommands added by their own modules with ``register(subparsers)``. They are imported when the
#: parser is built; one whose dependencies (rclpy, rosbags, matplotlib, ...) are missing still parses,
#: and exits 2 naming what is missing, so the core's commands work without ROS.
SUBCOMMAND_MODULES = {"experiments": "experiments", "benchmark": "lasa", "bench": "bench", "replay": "bagtools"}


def import_subcommand_module(name: str):
    """The subcommand module ``name``; ImportError becomes a UsageError naming the missing package."""
    try:
        return importlib.import_module(f".{name}", __package__)
    except ImportError as error:
        raise UsageError(f"this command needs {error.name or error}, which is not installed here "
                         "(pip install -r requirements.txt)") from None


def _unavailable(message: str):
    def run(args) -> int:
        raise UsageError(message)
    return run


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="promp-predictor",
                     description="Train ProMP libraries and predict how movements continue "
                                 "(Oikonomou et al., ICDL 2024).")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    train = commands.add_parser("train", help="train a library from demonstrations")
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

    evaluate = commands.add_parser("evaluate", help="score a predictor on test trajectories")
    evaluate.add_argument("trajectories", help=".npz, each key a trajectory (T,) or (T, D)")
    evaluate.add_argument("--library", required=True)
    evaluate.add_argument("--method", required=True, choices=METHODS)
    evaluate.add_argument("--fractions", default="0.25,0.5,0.75")
    evaluate.add_argument("--params", help="YAML mapping of predictor parameters")
    evaluate.add_argument("--json", required=True, help="where to write the errors")
    evaluate.set_defaults(func=cmd_evaluate)

    for command, name in SUBCOMMAND_MODULES.items():
        try:
            module = import_subcommand_module(name)
        except UsageError as error:
            unavailable = commands.add_parser(command, help=f"unavailable: {error}")
            unavailable.add_argument("arguments", nargs=argparse.REMAINDER)
            unavailable.set_defaults(func=_unavailable(f"{command}: {error}"))
            continue
        module.register(commands)
    return parser


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except (UsageError, DataError, LibraryFormatError, ValueError) as error:
        print(f"promp-predictor: error: {error}", file=sys.stderr)
        return 2
    except OSError as error:
        print(f"promp-predictor: error: {error.filename or ''}: {error.strerror or error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("promp-predictor: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
