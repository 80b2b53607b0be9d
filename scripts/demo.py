#!/usr/bin/env python3
"""``make demo``: the predictor node live on the bundled test bags, beside the baseline.

For each bag (the 7-joint arm, then the pen tip) it

1. starts the node (``python -m promp_predictor_ros.node``, what ``ros2 run``
   starts) in a ROS domain of its own, with ``config/predictor.yaml`` and the
   bag's library, and waits until it is up (its start-up line in its log: the
   first start after an install compiles the kernel);
2. replays the test bag into it live at its recorded timing
   (:func:`~promp_predictor_ros.live_replay.replay_live`): observations on the
   bag's topic, ``~/reset`` at every ``start:`` marker, and records what the
   node publishes into ``out/demo_<bag>_live`` (an mcap bag for Foxglove);
3. runs the same logic offline over the bag twice
   (:class:`~promp_predictor_ros.bagtools.SessionReplay`): with the library
   method, to check that the node processed every sample and that its means
   equal the offline ones, and with the baseline (Dermy et al.), to compare
   (the node equals the offline logic, so the live run is not repeated per
   method);
4. scores both methods' predictions made with 25, 50 and 75 % of each
   movement observed against the rest of the movement in the bag: mean
   distance, Mahalanobis error (Eq. 16), ±2 sd coverage and CRPS, over the
   remainder (past the predicted horizon, its end value);
5. feeds each movement of the bag to both methods by time, with the core's
   ``observe`` (:mod:`promp_predictor_ros.core.timed_evaluation`): live timing
   (the duration estimated online) beside the true phase (the movement's own
   duration), scored over the true remainder in time (every
   :data:`TIMED_STRIDE`-th sample, as the baseline's cost grows with the samples).

It then draws, for an in-library and a novel movement of each bag, both
methods' predicted mean and band against the truth at one observed fraction
(every joint of the arm, the pen in the table plane) into ``out/demo.png``,
and prints where the time went: ``make setup`` (the Makefile passes its
duration in ``PROMP_DEMO_SETUP_SECONDS`` and its start in
``PROMP_DEMO_STARTED``, seconds since the epoch), the node's start-up, the live
replay and the offline runs of each bag, and the figure.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Ellipse, Patch
from threadpoolctl import threadpool_limits

from promp_predictor_ros.bagtools import (
    BagError,
    SessionReplay,
    movements_from_bag,
    read_multi_arrays,
    read_observations,
)
from promp_predictor_ros.cli_support import load_params_file
from promp_predictor_ros.core import Method, ProMPLibrary
from promp_predictor_ros.core.evaluation import observed_index
from promp_predictor_ros.core.metrics import band_scores_of, mahalanobis_of, mean_distance_of
from promp_predictor_ros.core.parameters import TOOL_DEFAULTS, method_parameters
from promp_predictor_ros.core.timed_evaluation import evaluate_in_time
from promp_predictor_ros.core.timing import make_timed_predictor
from promp_predictor_ros.live_replay import replay_live
from promp_predictor_ros.node import interrupt
from promp_predictor_ros.node_interface import (
    FULLY_QUALIFIED_NODE_NAME,
    INPUT_TOPIC,
    NODE_NAME,
    InputType,
    prediction_topic,
)

ROOT = Path(__file__).resolve().parent.parent
FRACTIONS = (0.25, 0.5, 0.75)
MARKER_TOPIC = "/movement_markers"
PARAMS_FILE = ROOT / "config/predictor.yaml"
#: Differences between the node's means and the offline ones that count as equal.
EQUAL = 1e-12
#: The node's log line once it is up (after loading the library and compiling or loading its kernel).
START_UP_LINE = f"[{NODE_NAME}]: library "
START_UP_TIMEOUT = 300.0
#: How each method is drawn, and where its predictions come from.
METHOD_STYLES = {
    Method.LIBRARY: ("tab:blue", "library method (the node, live)"),
    Method.BASELINE: ("tab:orange", "baseline, Dermy et al. (offline)"),
}


@dataclass(frozen=True)
class Case:
    """One bundled test bag, its library and how the node is configured for it."""

    name: str
    bag: Path
    library: Path
    topic: str
    parameters: dict
    shown: tuple[str, str]        # the movements drawn in the figure (the first of each name): in the library, novel
    unit: str
    plane: bool                   # draw the movement in the x-y plane, not each DoF over time
    timed_stride: int             # every how many samples the timed evaluation feeds (about 25 Hz)


CASES = {
    "arm": Case("arm", ROOT / "bags/arm_test", ROOT / "config/arm_library.npz", "/joint_states",
                {"input_type": InputType.JOINT_STATE}, ("reach", "reach_and_wave"), "rad", plane=False,
                timed_stride=4),
    "point": Case("point", ROOT / "bags/point_test", ROOT / "config/point_library.yaml", "/tool_tip",
                  {"input_type": InputType.POINT, "point_axes": "xyz"}, ("circle", "circle_large"), "m",
                  plane=True, timed_stride=2),
}


@dataclass(frozen=True)
class OfflinePrediction:
    """A prediction the offline run of a bag published, as much of it as the demo uses."""

    index: int                    # of the observation it follows, among those the session processed
    mean: np.ndarray              # (T, D)
    variance: np.ndarray          # (T, D)
    phase: np.ndarray             # (T,)
    time: np.ndarray              # (T,) of each phase, s since movement_start (the prediction's time map)
    lower: np.ndarray             # (T, D)
    upper: np.ndarray             # (T, D)
    movement_start: float         # stamp of the movement's phase 0, s


@dataclass(frozen=True)
class ShownPrediction:
    """One method's predicted mean and band, on the time axis of the movement it predicts."""

    time: np.ndarray              # (T,) seconds since the movement's first sample
    mean: np.ndarray              # (T, D)
    lower: np.ndarray             # (T, D)
    upper: np.ndarray             # (T, D)


@dataclass(frozen=True)
class ShownMovement:
    """A movement of a bag as the figure draws it: the truth and each method's prediction at one fraction."""

    bag: str                      # e.g. bags/arm_test
    name: str
    novel: bool
    time: np.ndarray              # (K,) seconds since the movement's first sample
    values: np.ndarray            # (K, D)
    dof_names: tuple[str, ...]
    unit: str
    plane: bool
    fraction: float
    observed: int                 # index of the last observed sample
    predictions: dict             # Method -> ShownPrediction


@dataclass
class Timing:
    """Where the demo's time went: (what, seconds, note) in order."""

    rows: list = field(default_factory=list)

    def add(self, what: str, seconds: float, note: str = "") -> None:
        self.rows.append((what, seconds, note))

    def report(self, total: float) -> None:
        """The rows, the rest of ``total`` as 'other', and the total."""
        other = ("other", total - sum(seconds for _, seconds, _ in self.rows), "reading the bags, scoring, printing")
        print("\nwhere the time went")
        for what, seconds, note in [*self.rows, other, ("total", total, "")]:
            print(f"  {what:<26}{seconds:>7.1f} s" + (f"   {note}" if note else ""))


def start_node(case: Case, domain_id: int, log_path: Path) -> subprocess.Popen:
    """The predictor node as its own process, on ``case.topic``, in ``domain_id``."""
    arguments = [sys.executable, "-m", "promp_predictor_ros.node", "--ros-args",
                 "--params-file", str(PARAMS_FILE),
                 "-p", f"library_path:={case.library}", "-r", f"{INPUT_TOPIC}:={case.topic}"]
    for name, value in case.parameters.items():
        arguments += ["-p", f"{name}:={value}"]
    with open(log_path, "w") as log:
        return subprocess.Popen(arguments, env={**os.environ, "ROS_DOMAIN_ID": str(domain_id)},
                                stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)


def wait_until_up(node: subprocess.Popen, log_path: Path, timeout: float = START_UP_TIMEOUT) -> str:
    """Wait for the node's start-up line in its log; the line (it names the kernel)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for line in log_path.read_text(errors="replace").splitlines():
            if START_UP_LINE in line:
                return line
        if node.poll() is not None:
            raise SystemExit(f"demo: the node exited with status {node.returncode} at start-up; its log: {log_path}")
        time.sleep(0.1)
    interrupt(node, timeout=20)
    raise SystemExit(f"demo: the node was not up after {timeout:.0f} s; its log: {log_path}")


def stop_node(node: subprocess.Popen, log_path: Path) -> None:
    """Ctrl-C the node and check that it stopped cleanly."""
    if interrupt(node, timeout=20) != 0:
        raise SystemExit(f"demo: the node exited with status {node.returncode}; its log: {log_path}")


def offline_predictions(case: Case, method: Method) -> tuple[list[OfflinePrediction], float]:
    """Every prediction an offline run of ``case``'s bag publishes, in order; the run's seconds.

    The session gets the node's parameters: the params file's, the case's and ``method``. BLAS runs on one
    thread: the baseline's products of a few hundred rows gain nothing from more, and lose much on a busy machine.
    """
    started = time.monotonic()
    parameters = load_params_file(PARAMS_FILE)
    parameters.update(case.parameters, method=method)
    replay = SessionReplay(case.bag, ProMPLibrary.load(case.library), case.topic, MARKER_TOPIC, parameters)
    out, index = [], -1
    with threadpool_limits(limits=1, user_api="blas"):
        for _, _, _, _, outcome in replay:
            if outcome is None:
                continue
            index += 1
            if outcome.publish:
                prediction = outcome.prediction
                lower, upper = replay.session.band(prediction)
                out.append(OfflinePrediction(index, prediction.mean, prediction.variance, prediction.phase,
                                             prediction.time, lower, upper, replay.session.movement_start))
    return out, time.monotonic() - started


#: What the tables report per method and fraction: mean distance, Mahalanobis error (Eq. 16), ±2 sd coverage, CRPS.
SCORES = ("dist", "mahal", "cov2", "crps")


def remainder_errors(mean, variance, times, stamps, truth, observed: int, start: float) -> dict:
    """:data:`SCORES` of a prediction over the samples after ``observed``, its horizon at ``times`` (s since
    ``start``); past the horizon, its end value."""
    since = stamps[observed + 1:] - start
    truth = truth[observed + 1:]
    predicted = np.column_stack([np.interp(since, times, mean[:, d]) for d in range(mean.shape[1])])
    spread = np.column_stack([np.interp(since, times, variance[:, d]) for d in range(mean.shape[1])])
    band = band_scores_of(predicted, spread, truth)
    return {"dist": mean_distance_of(predicted, truth), "mahal": mahalanobis_of(predicted, spread, truth),
            "cov2": band["coverage"]["2"], "crps": band["crps"]}


def run_case(case: Case, out: Path, domain_id: int, rate: float, figure_fraction: float, timing: Timing):
    """Live replay into the node, the offline runs, checks, the error table; the movements the figure shows."""
    library = ProMPLibrary.load(case.library)
    live_bag = out / f"demo_{case.name}_live"
    log_path = out / f"demo_{case.name}_node.log"
    print(f"\n== {case.name}: {case.bag.relative_to(ROOT)} into the node (library {case.library.name}: "
          f"{', '.join(library.names)} over {library.n_dofs} DoFs), recorded in {live_bag}")
    observations = read_observations(case.bag, case.topic)
    log_times = np.array([o.log_time for o in observations])

    result, means, variances, lower, upper = run_live(case, live_bag, log_path, domain_id, rate, timing,
                                                               (log_times[-1] - log_times[0]) / 1e9)
    offline, seconds = offline_predictions(case, Method.LIBRARY)
    timing.add(f"{case.name}: offline library", seconds, "the node's logic over the bag, to check the node")
    baseline, seconds = offline_predictions(case, Method.BASELINE)
    timing.add(f"{case.name}: offline baseline", seconds,
               "the same with method baseline (each update conditions on the whole movement so far)")
    if len(means) != len(offline):
        raise SystemExit(f"demo: the node published {len(means)} predictions for the {len(offline)} samples it "
                         f"should have processed: it dropped input (a busy machine?); rerun with --rate 0.5")
    difference = max(float(np.max(np.abs(m - p.mean))) for m, p in zip(means, offline))
    print(f"node: {result.samples} samples in, {len(means)} predictions out, as many as offline; "
          f"max |node mean - offline mean| = {difference:.1e}")
    if difference > EQUAL:
        raise SystemExit("demo: the node's predictions differ from the offline run of the same logic")
    shown, movements = score_movements(case, library, log_times, offline, baseline,
                                       (means, variances, lower, upper), figure_fraction)
    started = time.monotonic()
    print_timed_table(case, timed_scores(case, library, movements))
    timing.add(f"{case.name}: fed by time", time.monotonic() - started,
               "both methods offline through observe, live and with the true phase")
    return shown


def run_live(case: Case, live_bag: Path, log_path: Path, domain_id: int, rate: float, timing: Timing,
             bag_seconds: float):
    """Start the node, replay the bag into it, stop it; the replay's result and the node's published arrays."""
    started = time.monotonic()
    node = start_node(case, domain_id, log_path)
    start_up = wait_until_up(node, log_path)
    kernel = ("compiled kernel (compiled at the first start after an install, then loaded from numba's cache)"
              if "compiled kernel" in start_up else "numpy kernel")
    timing.add(f"{case.name}: node start-up", time.monotonic() - started, f"imports, library, {kernel}")
    started = time.monotonic()
    try:
        result = replay_live(case.bag, live_bag, topic=case.topic, marker_topic=MARKER_TOPIC,
                             node=FULLY_QUALIFIED_NODE_NAME, rate=rate, overwrite=True, discovery_timeout=30.0)
    except BagError as error:
        stop_node(node, log_path)
        raise SystemExit(f"demo: {error}; node log: {log_path}") from None
    stop_node(node, log_path)
    timing.add(f"{case.name}: live replay", time.monotonic() - started,
               f"{bag_seconds / rate:.1f} s of bag at {rate:g}x, discovery, waits at resets")
    return (result, *(read_multi_arrays(live_bag, prediction_topic(name))
                      for name in ("mean", "variance", "lower", "upper")))


def movement_label(movement) -> str:
    """A movement's name and its duration, s (the test bags hold draws of one primitive at several speeds)."""
    return f"{movement.primitive} {movement.stamps[-1] - movement.stamps[0]:.1f}s"


def score_movements(case: Case, library: ProMPLibrary, log_times, offline, baseline, live,
                    figure_fraction: float) -> tuple[list[ShownMovement], list]:
    """Print both methods' scores per movement; the movements the figure shows, and the bag's movements.

    The node's arrays are placed in time by the offline run's time map of the same prediction (they are equal).
    """
    means, variances, lower, upper = live
    by_sample = {prediction.index: k for k, prediction in enumerate(offline)}
    movements, _ = movements_from_bag(case.bag, case.topic, marker_topic=MARKER_TOPIC,
                                      dof_names=library.dof_names)
    rows, shown = [], []
    for movement in movements:
        first = int(np.searchsorted(log_times, movement.log_times[0]))
        novel = movement.primitive not in library.names
        row = {"movement": movement_label(movement), "novel": novel,
               "scores": {Method.LIBRARY: [], Method.BASELINE: []}}
        drawn = movement.primitive in case.shown and movement.primitive not in {m.name for m in shown}
        for fraction in FRACTIONS:
            observed = observed_index(len(movement.stamps), fraction)
            k = by_sample[first + observed]
            start = offline[k].movement_start
            row["scores"][Method.LIBRARY].append(remainder_errors(means[k], variances[k], offline[k].time,
                                                                  movement.stamps, movement.values, observed, start))
            prediction = baseline[k]
            row["scores"][Method.BASELINE].append(remainder_errors(prediction.mean, prediction.variance,
                                                                   prediction.time, movement.stamps,
                                                                   movement.values, observed, start))
            if drawn and fraction == figure_fraction:
                since = start - movement.stamps[0]
                shown.append(ShownMovement(
                    bag=str(case.bag.relative_to(ROOT)), name=movement.primitive, novel=novel,
                    time=movement.stamps - movement.stamps[0],
                    values=movement.values, dof_names=library.dof_names, unit=case.unit, plane=case.plane,
                    fraction=fraction, observed=observed,
                    predictions={
                        Method.LIBRARY: ShownPrediction(since + offline[k].time, means[k], lower[k], upper[k]),
                        Method.BASELINE: ShownPrediction(since + prediction.time, prediction.mean,
                                                         prediction.lower, prediction.upper)}))
        rows.append(row)
    missing = set(case.shown) - {movement.name for movement in shown}
    if missing:
        raise SystemExit(f"demo: {case.bag.name} has no movement {', '.join(sorted(missing))} to draw")
    print_table(case, rows)
    return sorted(shown, key=lambda movement: case.shown.index(movement.name)), movements


#: How the tables name each method's predictions.
TABLE_METHODS = {Method.LIBRARY: "library (node)", Method.BASELINE: "baseline"}


def _grouped(rows) -> list:
    """(label, kind, rows) for each movement, then the means over the in-library and the novel ones."""
    lines = [(row["movement"], "novel" if row["novel"] else "in lib", [row]) for row in rows]
    lines += [("mean in library", "", [r for r in rows if not r["novel"]]),
              ("mean novel", "", [r for r in rows if r["novel"]])]
    return [line for line in lines if line[2]]


def print_table(case: Case, rows) -> None:
    """The node's (library method) and the offline baseline's scores per movement and fraction."""
    percent = [f"{int(100 * f)}%" for f in FRACTIONS]
    print(f"prediction scores with 25/50/75 % of each movement observed, over the rest: mean distance "
          f"({case.unit}), Mahalanobis error, fraction within ±2 sd (cov2), CRPS ({case.unit}); the library method "
          f"as the node published it, the baseline (Dermy et al.) offline on the same samples")
    print(f"{'movement':<20}{'':<8}{'method':<16}" + "".join(f"{name + '@' + p:>11}" for name in SCORES
                                                           for p in percent))
    for label, kind, selected in _grouped(rows):
        for method, name in TABLE_METHODS.items():
            scores = [[np.mean([r["scores"][method][i][key] for r in selected]) for i in range(len(FRACTIONS))]
                      for key in SCORES]
            print(f"{label:<20}{kind:<8}{name:<16}" + "".join(
                f"{v:>11.2f}" if key in ("mahal", "cov2") else f"{v:>11.4f}"
                for key, series in zip(SCORES, scores) for v in series))
            label, kind = "", ""


#: The timings of the timed evaluation: the duration estimated online, and the movement's own.
TIMINGS = ("live", "true")


def timed_scores(case: Case, library: ProMPLibrary, movements) -> list:
    """Both methods fed each movement by time (``observe``), live and with the true phase, every
    ``case.timed_stride``-th sample: per movement the scores of :func:`~.core.timed_evaluation.evaluate_in_time`."""
    per_method = method_parameters({**TOOL_DEFAULTS, **load_params_file(PARAMS_FILE, predictor_only=True)})
    predictors = {method: make_timed_predictor(method, library, **per_method[method]) for method in Method}
    rows = []
    with threadpool_limits(limits=1, user_api="blas"):
        for movement in movements:
            times = movement.stamps[::case.timed_stride] - movement.stamps[0]
            values = movement.values[::case.timed_stride]
            novel = movement.primitive not in library.names
            rows.append({"movement": movement_label(movement), "novel": novel,
                         "scores": {(method, timing): evaluate_in_time(predictor, times, values, FRACTIONS, timing)
                                    for method, predictor in predictors.items() for timing in TIMINGS}})
    return rows


def print_timed_table(case: Case, rows) -> None:
    """Per movement and method, fed by time: live mean distance, ±2 sd coverage, CRPS and |duration error|, and
    the mean distance with the true phase."""
    percent = [f"{int(100 * f)}%" for f in FRACTIONS]
    columns = (("dist", "live", "mean_distance"), ("cov2", "live", "coverage"), ("crps", "live", "crps"),
               ("durerr", "live", "duration"), ("true", "true", "mean_distance"))
    print(f"\nboth methods fed by time (observe, offline, 1 sample in {case.timed_stride}): live timing (the "
          f"duration estimated online) mean distance ({case.unit}), ±2 sd coverage, CRPS ({case.unit}), "
          f"|estimated / true duration - 1|; last columns: mean distance with the true phase")
    print(f"{'movement':<20}{'':<8}{'method':<16}" + "".join(f"{name + '@' + p:>11}" for name, _, _ in columns
                                                           for p in percent))
    for label, kind, selected in _grouped(rows):
        for method in Method:
            cells = []
            for name, timing, key in columns:
                runs = [r["scores"][method, timing] for r in selected]
                if key == "coverage":
                    series = np.mean([run[key]["2"] for run in runs], axis=0)
                elif key == "duration":
                    series = np.mean([np.abs(np.asarray(run[key]) / run["true_duration"] - 1) for run in runs], axis=0)
                else:
                    series = np.mean([run[key] for run in runs], axis=0)
                cells += [f"{v:>11.2f}" if name == "cov2" else f"{v:>11.1%}" if name == "durerr" else f"{v:>11.4f}"
                          for v in series]
            print(f"{label:<20}{kind:<8}{method.value:<16}" + "".join(cells))
            label, kind = "", ""


def _draw_over_time(ax, movement: ShownMovement, dof: int) -> None:
    for method, prediction in movement.predictions.items():
        color = METHOD_STYLES[method][0]
        ax.fill_between(prediction.time, prediction.lower[:, dof], prediction.upper[:, dof], color=color,
                        alpha=0.2, lw=0)
        ax.plot(prediction.time, prediction.mean[:, dof], color=color, lw=1.3)
    ax.plot(movement.time, movement.values[:, dof], color="black", lw=0.9, ls="--")
    ax.plot(movement.time[:movement.observed + 1], movement.values[:movement.observed + 1, dof], color="black",
            lw=2.2)
    ax.axvline(movement.time[movement.observed], color="gray", lw=0.7, ls=":")
    ax.set_title(f"{movement.dof_names[dof]} ({movement.unit})", fontsize=9)
    ax.set_xlabel("s since the movement start", fontsize=8)


def _draw_in_plane(ax, movement: ShownMovement) -> None:
    for method, prediction in movement.predictions.items():
        color = METHOD_STYLES[method][0]
        for k in range(0, len(prediction.mean), 4):
            ax.add_patch(Ellipse(prediction.mean[k, :2], prediction.upper[k, 0] - prediction.lower[k, 0],
                                 prediction.upper[k, 1] - prediction.lower[k, 1], color=color, alpha=0.1, lw=0))
        ax.plot(prediction.mean[:, 0], prediction.mean[:, 1], color=color, lw=1.3)
    ax.plot(movement.values[:, 0], movement.values[:, 1], color="black", lw=0.9, ls="--")
    ax.plot(movement.values[:movement.observed + 1, 0], movement.values[:movement.observed + 1, 1], color="black",
            lw=2.2)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{movement.dof_names[0]}-{movement.dof_names[1]} plane ({movement.unit})", fontsize=9)


def plot(rows: list[list[ShownMovement]], path: Path) -> Figure:
    """Each method's mean and band against the truth, a row of movements at a time, written to ``path``.

    A movement over time gets a panel per DoF, one in the plane (``plane``) a single x-y panel.
    """
    columns = [[1 if movement.plane else len(movement.dof_names) for movement in row] for row in rows]
    width = max(sum(counts) for counts in columns)
    heights = [4.2 if any(movement.plane for movement in row) else 2.9 for row in rows]
    figure = Figure(figsize=(2.5 * width, sum(heights) + 0.9), layout="constrained")
    row_figures = figure.subfigures(len(rows), 1, squeeze=False, height_ratios=heights)[:, 0]
    for row_figure, row, counts in zip(row_figures, rows, columns):
        shares = [count if len(row) == 1 else width / len(row) for count in counts]
        for movement_figure, movement, count in zip(row_figure.subfigures(1, len(row), squeeze=False,
                                                                          width_ratios=shares)[0], row, counts):
            axes = movement_figure.subplots(1, count, squeeze=False)[0]
            if movement.plane:
                _draw_in_plane(axes[0], movement)
            else:
                for dof, ax in enumerate(axes):
                    _draw_over_time(ax, movement, dof)
            for ax in axes:
                ax.tick_params(labelsize=7)
            kind = "novel" if movement.novel else "in the library"
            movement_figure.suptitle(f"{movement.bag}: '{movement.name}' ({kind}), "
                                     f"{round(100 * movement.fraction)} % observed",
                                     fontsize=10, fontweight="bold", x=0.01, ha="left")
    movements = [movement for row in rows for movement in row]
    band = " / ".join(f"{p} %" for p in sorted({round(100 * movement.fraction) for movement in movements}))
    handles = [item for color, label in METHOD_STYLES.values()
               for item in (Line2D([], [], color=color, lw=1.3, label=f"{label}: mean"),
                            Patch(color=color, alpha=0.2, label=f"{label}: band (mean ± band_sigma sd)"))]
    handles += [Line2D([], [], color="black", lw=2.2, label=f"observed ({band} of the movement)"),
                Line2D([], [], color="black", lw=0.9, ls="--", label="truth (the rest of the movement)")]
    figure.legend(handles=handles, loc="outside lower center", ncols=3, fontsize=8, frameon=False)
    figure.suptitle(f"{NODE_NAME}: predicted mean and band against the truth, {band} of each movement observed",
                    fontsize=12)
    figure.savefig(path, dpi=100)
    return figure


def default_domain_id() -> int:
    """``PROMP_DEMO_DOMAIN_ID``, else ``ROS_DOMAIN_ID``, else one of 101..200 derived from the process id."""
    for variable in ("PROMP_DEMO_DOMAIN_ID", "ROS_DOMAIN_ID"):
        if os.environ.get(variable, "").strip():
            return int(os.environ[variable])
    return 101 + os.getpid() % 100


def main(argv=None) -> int:
    started = time.time()
    parser = argparse.ArgumentParser(description="The predictor node live on the bundled test bags.")
    parser.add_argument("--bags", default="arm,point", help="comma-separated: arm, point (default both)")
    parser.add_argument("--rate", type=float, default=1.0, help="replay speed-up (default 1: recorded timing)")
    parser.add_argument("--fraction", type=float, choices=FRACTIONS, default=0.5,
                        help="observed fraction the figure shows (default 0.5)")
    parser.add_argument("--out", type=Path, default=ROOT / "out", help="output folder (default out/)")
    parser.add_argument("--domain-id", type=int, default=default_domain_id(),
                        help="ROS domain of the node and the replay (default: $PROMP_DEMO_DOMAIN_ID, else "
                             "$ROS_DOMAIN_ID, else 101 + pid %% 100)")
    args = parser.parse_args(argv)
    names = [name.strip() for name in args.bags.split(",") if name.strip()]
    unknown = [name for name in names if name not in CASES]
    if unknown or not names:
        parser.error(f"--bags: choose from {', '.join(CASES)}, got {args.bags!r}")
    os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"          # the node and the replay: this host only
    args.out.mkdir(parents=True, exist_ok=True)
    print(f"ROS_DOMAIN_ID={args.domain_id}; replay at {args.rate:g}x recorded timing")
    timing = Timing()
    if os.environ.get("PROMP_DEMO_STARTED", "").strip():              # run by make demo
        setup_seconds = float(os.environ["PROMP_DEMO_SETUP_SECONDS"])
        timing.add("make setup (.venv)", setup_seconds, "creates .venv when it is missing or out of date")
        setup_done = float(os.environ["PROMP_DEMO_STARTED"]) + setup_seconds
        timing.add("demo.py imports", started - setup_done, "numpy, matplotlib, rclpy, the bag tools")
        started = float(os.environ["PROMP_DEMO_STARTED"])
    rows = []
    for name in names:
        case = CASES[name]
        shown = run_case(case, args.out, args.domain_id, args.rate, args.fraction, timing)
        rows += [shown] if case.plane else [[movement] for movement in shown]
    figure_started = time.monotonic()
    figure = args.out / "demo.png"
    plot(rows, figure)
    timing.add("figure", time.monotonic() - figure_started, str(figure))
    print(f"\nwrote {figure}")
    timing.report(time.time() - started)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
