"""``promp-predictor replay``: a bag through the predictor, offline or live, its predictions recorded in a new bag.

The offline replay (:func:`~promp_predictor_ros.bagtools.replay_offline`) needs
no rclpy; ``--live`` (:mod:`promp_predictor_ros.live_replay`) does, and is
imported only when asked for.
"""

from __future__ import annotations

import math
import sys

from tqdm import tqdm

from .bagtools import MARKER_START, NODE_NAMESPACE, ReplayResult, replay_offline
from .cli_support import UsageError, check_npz_archive, import_command_module, load_params_file
from .core import ProMPLibrary
from .core.learning import LearningMode, Verdict
from .package_share import resolve_library_path
from .session_learning import LEARNING_PARAMETER_NAMES, SessionLearning

#: Default seconds ``replay --live`` waits for the node (``--wait``).
LIVE_WAIT = 120.0


def _summary(result: ReplayResult, node: str) -> str:
    predictions = result.written.get(f"{node}/mean", 0)
    topics = ", ".join(f"{topic} ({count})" for topic, count in result.written.items())
    return (f"wrote {result.out}: {result.samples} samples of {result.topic}, {predictions} predictions; "
            f"messages per topic: {topics}")


def _library_file(library: str | None, parameters: dict):
    """``--library``, else the ``library_path`` of ``--params`` found as the node finds it."""
    if library:
        check_npz_archive(library)
        return library
    library_path = parameters.get("library_path")
    if library_path is None:
        raise UsageError("replay: give --library, or --params with a library_path (or use --live with a running "
                         "node)")
    if not isinstance(library_path, str) or not library_path:
        raise UsageError(f"--params: library_path must be a file name, got {library_path!r}")
    path = resolve_library_path(library_path)
    check_npz_archive(path)
    return path


def _decision_line(number: int, decision) -> str:
    evidence = decision.evidence
    what = {Verdict.ADDED: f"added as {decision.primitive}", Verdict.MERGED: f"merged into {decision.primitive}",
            Verdict.IGNORED: f"ignored ({decision.reason})"}[decision.verdict]
    nearest = evidence.get("nearest")
    detail = (f", nearest {nearest} at novelty {evidence['novelty'][nearest]['n_d_shape']:.3f}" if nearest else "")
    if "distinct_ratio" in evidence:
        detail += f" ({evidence['distinct_ratio']:.2f} of the second nearest's)"
    applied = "" if decision.applied or decision.verdict == Verdict.IGNORED else " (suggested)"
    return (f"learning: movement {number} (ended {evidence['ended']}, {evidence['duration']:.2f} s, "
            f"{evidence['n_samples']} samples): {what}{applied}{detail}")


def _learning_options(args, parameters: dict) -> tuple[LearningMode, dict]:
    """The learning mode (``--learning``, else the ``learning`` of --params, else off) and parameters; both are
    taken out of ``parameters``."""
    mode = parameters.pop("learning", LearningMode.OFF)
    values = {name: parameters.pop(name) for name in LEARNING_PARAMETER_NAMES if name in parameters}
    mode = args.learning or mode
    if mode not in tuple(LearningMode):
        raise UsageError(f"--params: learning must be one of {', '.join(LearningMode)}, got {mode!r}")
    if args.save_library and mode != LearningMode.AUTO:
        raise UsageError("--save-library needs --learning auto (nothing is learnt otherwise)")
    if args.save_library and not args.save_library.lower().endswith((".npz", ".yaml", ".yml")):
        raise UsageError(f"--save-library: {args.save_library} must end in .npz or .yaml")
    return LearningMode(mode), values


class _ReplayLearning:
    """The replay's ``observe`` callback: its samples and markers to a :class:`SessionLearning` of its session."""

    def __init__(self, mode: LearningMode, parameters: dict):
        self.mode, self.parameters = mode, parameters
        self.learning: SessionLearning | None = None

    def __call__(self, session, message, outcome) -> None:
        if self.learning is None:
            try:
                self.learning = SessionLearning(session, self.mode, self.parameters)
            except ValueError as error:
                raise UsageError(f"--params: {error}") from None
        if outcome is None:
            if message.data.strip().startswith(MARKER_START):        # the session has just reset
                self.learning.end_movement("reset")
                self.learning.before_reset()
        else:
            self.learning.observe(outcome)


def cmd_replay(args) -> int:
    """``promp-predictor replay``: offline through the node's logic, or live through a running node."""
    if not args.rate > 0:
        raise UsageError(f"--rate must be > 0, got {args.rate}")
    if not 0 < args.wait < math.inf:
        raise UsageError(f"--wait must be a finite number of seconds > 0, got {args.wait}")
    if args.live:
        if args.library or args.params or args.learning or args.save_library:
            raise UsageError("--library, --params, --learning and --save-library are for the offline replay; with "
                             "--live the running node's library and parameters apply")
        live_replay = import_command_module("live_replay", needed_by="replay --live")
        result = live_replay.replay_live(args.bag, args.out, topic=args.topic, marker_topic=args.marker_topic,
                                         node=args.node, rate=args.rate, overwrite=args.overwrite,
                                         sync_resets=args.sync_resets, discovery_timeout=args.wait)
        print(_summary(result, args.node))
        return 0
    parameters = load_params_file(args.params) if args.params else {}
    mode, learning_values = _learning_options(args, parameters)
    library_file = _library_file(args.library, parameters)
    library = ProMPLibrary.load(library_file)
    learning = None if mode == LearningMode.OFF else _ReplayLearning(mode, learning_values)
    bars = []                              # opened with the first sample, once the inputs are checked

    def progress(done, total):
        if not bars:
            bars.append(tqdm(total=total, unit=" samples", desc="replay", leave=False, file=sys.stderr))
        bars[0].update(done - bars[0].n)

    try:
        result = replay_offline(args.bag, library, args.out, topic=args.topic, marker_topic=args.marker_topic,
                                parameters=parameters, node=args.node, overwrite=args.overwrite,
                                progress=progress, observe=learning)
    finally:
        for bar in bars:
            bar.close()
    dropped = ", ".join(f"{reason} {count}" for reason, count in result.drops.items() if count) or "none"
    if not args.library:
        print(f"replay: library {library_file} (library_path of --params)", file=sys.stderr)
    print(_summary(result, args.node))
    movements = result.counts["movements"] - result.movements_before_markers
    before = (f" (and {result.movements_before_markers} before the first marker)"
              if result.movements_before_markers else "")
    print(f"movements {movements}{before}, processed {result.counts['processed']}, "
          f"idle {result.counts['idle']}, dropped: {dropped}")
    if learning is not None and learning.learning is not None:
        _report_learning(learning.learning, mode, args.save_library)
    return 0


def _report_learning(learning: SessionLearning, mode: LearningMode, save_library: str | None) -> None:
    learning.end_movement("end_of_data")
    for number, decision in enumerate(learning.decisions, 1):
        print(_decision_line(number, decision))
    counts = learning.learner.counts
    print(f"learning ({mode}): added {counts['added']}, merged {counts['merged']}, ignored {counts['ignored']}; "
          f"library: {', '.join(f'{p.name} ({p.n_demos})' for p in learning.library.primitives)}")
    if save_library:
        learning.library.save(save_library)
        print(f"wrote {save_library}")


def register(subparsers) -> None:
    """Add the ``replay`` subcommand."""
    parser = subparsers.add_parser(
        "replay", help="run the predictor over a bag and record its predictions in a new mcap bag",
        description="Offline (default): feed the bag's observations through the node's logic "
                    "(PredictionSession) and write every prediction on the node's topics and types into a "
                    "new rosbag2 mcap bag, with the input copied. --live: publish the bag over ROS at its "
                    "recorded timing to a running predictor node and record what it publishes.")
    parser.add_argument("bag", help="rosbag2 folder or .mcap file")
    parser.add_argument("--out", required=True, help="rosbag2 folder to create")
    parser.add_argument("--library", help="library file (.npz or .yaml), offline replay (default: the "
                                          "library_path of --params, found as the node finds it)")
    parser.add_argument("--topic", help="JointState or PointStamped topic (default: the bag's only one)")
    parser.add_argument("--marker-topic", help="std_msgs/String movement markers; each 'start:<primitive>' "
                                               "resets the predictor as ~/reset does")
    parser.add_argument("--params", help="node parameters (a ROS params file such as config/predictor.yaml, "
                                         "or a plain mapping), offline replay")
    parser.add_argument("--node", default=NODE_NAMESPACE,
                        help=f"node name of the prediction topics (default {NODE_NAMESPACE})")
    parser.add_argument("--live", action="store_true", help="replay over ROS into a running node")
    parser.add_argument("--rate", type=float, default=1.0, help="--live: speed-up of the recorded timing (default 1)")
    parser.add_argument("--wait", type=float, default=LIVE_WAIT,
                        help=f"--live: seconds to wait for the node to appear, and for each of its answers (default "
                             f"{LIVE_WAIT:g}: a node's first start after an install compiles its kernel, about 40 s, "
                             "and is not discovered before)")
    parser.add_argument("--no-sync-resets", dest="sync_resets", action="store_false",
                        help="--live: call ~/reset at the markers' recorded times instead of pausing first until "
                             "the node's /diagnostics show it has every sample sent so far")
    parser.add_argument("--overwrite", action="store_true", help="replace --out if it is a bag")
    parser.add_argument("--learning", choices=tuple(LearningMode),
                        help="offline replay: at each end of a movement decide added / merged / ignored (suggest: "
                             "report; auto: also grow the library, used from the next movement on); default the "
                             "learning of --params, else off")
    parser.add_argument("--save-library", help="with --learning auto: write the grown library here (.npz or .yaml)")
    parser.set_defaults(func=cmd_replay)
