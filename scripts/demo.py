#!/usr/bin/env python3
"""``make demo``: the predictor node live on the bundled test bags.

For each bag (the 7-joint arm, then the pen tip) it

1. starts the node (``python -m promp_predictor_ros.node``, what ``ros2 run``
   starts) in a ROS domain of its own, with ``config/predictor.yaml`` and the
   bag's library;
2. replays the test bag into it live at its recorded timing
   (:func:`~promp_predictor_ros.live_replay.replay_live`): observations on the
   bag's topic, ``~/reset`` at every ``start:`` marker, and records what the
   node publishes into ``out/demo_<bag>_live`` (an mcap bag for Foxglove);
3. checks that the node processed every sample and that its means equal an
   offline run of the same logic (:class:`~promp_predictor_ros.bagtools.SessionReplay`);
4. scores the node's predictions made with 25, 50 and 75 % of each movement
   observed against the rest of the movement in the bag: mean distance and
   Mahalanobis error (Eq. 16), over the remainder up to the end of the
   predicted horizon.

It then draws the predicted band against the truth for one novel movement of
each bag into ``out/demo.png``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from promp_predictor_ros.bagtools import (
    BagError,
    SessionReplay,
    movements_from_bag,
    read_multi_arrays,
    read_observations,
)
from promp_predictor_ros.cli_support import load_params_file
from promp_predictor_ros.core import ProMPLibrary
from promp_predictor_ros.core.evaluation import observed_index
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


@dataclass(frozen=True)
class Case:
    """One bundled test bag, its library and how the node is configured for it."""

    name: str
    bag: Path
    library: Path
    topic: str
    parameters: dict
    show: str                      # the movement drawn in the figure
    unit: str


CASES = {
    "arm": Case("arm", ROOT / "bags/arm_test", ROOT / "config/arm_library.npz", "/joint_states",
                {"input_type": InputType.JOINT_STATE}, "reach_and_wave", "rad"),
    "point": Case("point", ROOT / "bags/point_test", ROOT / "config/point_library.yaml", "/tool_tip",
                  {"input_type": InputType.POINT, "point_axes": "xyz"}, "circle_large", "m"),
}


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


def stop_node(node: subprocess.Popen, log_path: Path) -> None:
    """Ctrl-C the node and check that it stopped cleanly."""
    if interrupt(node, timeout=20) != 0:
        raise SystemExit(f"demo: the node exited with status {node.returncode}; its log: {log_path}")


def offline_predictions(case: Case, library: ProMPLibrary, method: str | None = None) -> tuple[list, float]:
    """(observation index, prediction, movement start) of every published outcome, in order, and the duration.

    The session gets the node's parameters: the params file's and the case's (and ``method`` when given).
    """
    parameters = load_params_file(PARAMS_FILE)
    parameters.update(case.parameters, **({"method": method} if method else {}))
    replay = SessionReplay(case.bag, library, case.topic, MARKER_TOPIC, parameters)
    out, index = [], -1
    for _, _, _, _, outcome in replay:
        if outcome is None:
            continue
        index += 1
        if outcome.publish:
            out.append((index, outcome.prediction, replay.session.movement_start))
    return out, replay.session.duration


def remainder_errors(mean, variance, horizon, stamps, truth, observed: int, start: float, duration: float):
    """Mean distance and Mahalanobis error over the samples after ``observed`` inside the horizon."""
    phase = (stamps[observed + 1:] - start) / duration
    inside = phase <= horizon[-1]
    phase, truth = phase[inside], truth[observed + 1:][inside]
    predicted = np.column_stack([np.interp(phase, horizon, mean[:, d]) for d in range(mean.shape[1])])
    spread = np.column_stack([np.interp(phase, horizon, variance[:, d]) for d in range(mean.shape[1])])
    error = truth - predicted
    return float(np.mean(np.linalg.norm(error, axis=1))), float(np.mean(np.sqrt(np.sum(error ** 2 / spread, axis=1))))


def run_case(case: Case, out: Path, domain_id: int, rate: float) -> dict:
    """Live replay into the node, checks, and the errors of every movement."""
    library = ProMPLibrary.load(case.library)
    live_bag = out / f"demo_{case.name}_live"
    log_path = out / f"demo_{case.name}_node.log"
    print(f"\n== {case.name}: {case.bag.relative_to(ROOT)} into the node (library {case.library.name}: "
          f"{', '.join(library.names)} over {library.n_dofs} DoFs), recorded in {live_bag}")
    node = start_node(case, domain_id, log_path)
    try:
        result = replay_live(case.bag, live_bag, topic=case.topic, marker_topic=MARKER_TOPIC,
                             node=FULLY_QUALIFIED_NODE_NAME, rate=rate, overwrite=True, discovery_timeout=30.0)
    except BagError as error:
        stop_node(node, log_path)
        raise SystemExit(f"demo: {error}; node log: {log_path}") from None
    stop_node(node, log_path)

    means, variances, lower, upper, horizon = (read_multi_arrays(live_bag, prediction_topic(name))
                                               for name in ("mean", "variance", "lower", "upper", "phase"))
    offline, duration = offline_predictions(case, library)
    baseline, _ = offline_predictions(case, library, method="baseline")
    if len(means) != len(offline):
        raise SystemExit(f"demo: the node published {len(means)} predictions for the {len(offline)} samples it "
                         f"should have processed: it dropped input (a busy machine?); rerun with --rate 0.5")
    difference = max(float(np.max(np.abs(m - p.mean))) for m, (_, p, _) in zip(means, offline))
    print(f"node: {result.samples} samples in, {len(means)} predictions out, as many as offline; "
          f"max |node mean - offline mean| = {difference:.1e}")
    if difference > EQUAL:
        raise SystemExit("demo: the node's predictions differ from the offline run of the same logic")

    observations = read_observations(case.bag, case.topic)
    log_times = np.array([o.log_time for o in observations])
    by_sample = {index: k for k, (index, _, _) in enumerate(offline)}
    movements, _ = movements_from_bag(case.bag, case.topic, marker_topic=MARKER_TOPIC,
                                      dof_names=library.dof_names)
    rows = []
    for movement in movements:
        first = int(np.searchsorted(log_times, movement.log_times[0]))
        row = {"movement": movement.primitive, "novel": movement.primitive not in library.names,
               "errors": [], "baseline_distance": [], "predictions": {}}
        for fraction in FRACTIONS:
            observed = observed_index(len(movement.stamps), fraction)
            k = by_sample[first + observed]
            start = offline[k][2]
            row["errors"].append(remainder_errors(means[k], variances[k], horizon[k], movement.stamps,
                                                  movement.values, observed, start, duration))
            prediction = baseline[k][1]
            row["baseline_distance"].append(remainder_errors(prediction.mean, prediction.variance, prediction.phase,
                                                             movement.stamps, movement.values, observed, start,
                                                             duration)[0])
            row["predictions"][fraction] = (observed, start, means[k], lower[k], upper[k], horizon[k])
        row["movement_data"] = movement
        rows.append(row)
    print_table(case, rows)
    return {"case": case, "rows": rows, "duration": duration, "library": library}


def print_table(case: Case, rows) -> None:
    percent = [f"{int(100 * f)}%" for f in FRACTIONS]
    print(f"prediction errors of the node with 25/50/75 % of each movement observed: mean distance "
          f"({case.unit}) and Mahalanobis error over the rest; last columns: the baseline (Dermy et al.) "
          f"offline on the same samples, mean distance")
    print(f"{'movement':<16}{'':<8}" + "".join(f"{'dist@' + p:>10}" for p in percent)
          + "".join(f"{'mahal@' + p:>11}" for p in percent) + "".join(f"{'base@' + p:>10}" for p in percent))
    lines = [(row["movement"], "novel" if row["novel"] else "in lib", [row]) for row in rows]
    lines += [("mean in library", "", [r for r in rows if not r["novel"]]),
              ("mean novel", "", [r for r in rows if r["novel"]])]
    for label, kind, selected in lines:
        if not selected:
            continue
        errors = np.mean([r["errors"] for r in selected], axis=0)
        baseline = np.mean([r["baseline_distance"] for r in selected], axis=0)
        print(f"{label:<16}{kind:<8}" + "".join(f"{d:>10.4f}" for d in errors[:, 0])
              + "".join(f"{m:>11.2f}" for m in errors[:, 1]) + "".join(f"{b:>10.4f}" for b in baseline))


def plot(results, path: Path) -> None:
    """Predicted band against the truth at each observed fraction: arm joints over time, pen in the table plane."""
    arm = next((r for r in results if r["case"].name == "arm"), None)
    pen = next((r for r in results if r["case"].name == "point"), None)
    joints = [0, 1, 3, 4] if arm else []
    columns = len(joints) + (1 if pen else 0)
    figure = Figure(figsize=(4.2 * columns, 3.3 * len(FRACTIONS)), layout="constrained")
    axes = figure.subplots(len(FRACTIONS), columns, squeeze=False)
    if arm:
        row = next(r for r in arm["rows"] if r["movement"] == arm["case"].show)
        movement = row["movement_data"]
        for i, fraction in enumerate(FRACTIONS):
            observed, start, mean, low, high, horizon = row["predictions"][fraction]
            t_truth = movement.stamps - movement.stamps[0]
            t_pred = start - movement.stamps[0] + horizon * arm["duration"]
            for j, joint in enumerate(joints):
                ax = axes[i, j]
                ax.fill_between(t_pred, low[:, joint], high[:, joint], color="tab:blue", alpha=0.25,
                                label="predicted ±2σ")
                ax.plot(t_pred, mean[:, joint], color="tab:blue", label="predicted mean")
                ax.plot(t_truth, movement.values[:, joint], color="black", lw=0.8, ls="--", label="truth")
                ax.plot(t_truth[:observed + 1], movement.values[:observed + 1, joint], color="black", lw=2.2,
                        label="observed")
                ax.axvline(t_truth[observed], color="gray", lw=0.6)
                ax.set_title(f"arm '{movement.primitive}', {arm['library'].dof_names[joint]}, "
                             f"{int(100 * fraction)}% observed", fontsize=9)
                ax.set_xlabel("time since movement start (s)", fontsize=8)
                ax.set_ylabel("rad", fontsize=8)
    if pen:
        row = next(r for r in pen["rows"] if r["movement"] == pen["case"].show)
        movement = row["movement_data"]
        for i, fraction in enumerate(FRACTIONS):
            observed, start, mean, low, high, horizon = row["predictions"][fraction]
            ax = axes[i, -1]
            for k in range(0, len(mean), 4):
                ax.add_patch(Ellipse(mean[k, :2], high[k, 0] - low[k, 0], high[k, 1] - low[k, 1],
                                     color="tab:blue", alpha=0.12, lw=0))
            ax.plot(mean[:, 0], mean[:, 1], color="tab:blue", label="predicted mean (±2σ ellipses)")
            ax.plot(movement.values[:, 0], movement.values[:, 1], color="black", lw=0.8, ls="--", label="truth")
            ax.plot(movement.values[:observed + 1, 0], movement.values[:observed + 1, 1], color="black", lw=2.2,
                    label="observed")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_title(f"pen '{movement.primitive}' (x-y), {int(100 * fraction)}% observed", fontsize=9)
            ax.set_xlabel("x (m)", fontsize=8)
            ax.set_ylabel("y (m)", fontsize=8)
    axes[0, 0].legend(fontsize=7, loc="best")
    if pen:
        axes[0, -1].legend(fontsize=7, loc="best")
    for ax in axes.flat:
        ax.tick_params(labelsize=7)
    figure.suptitle(f"{NODE_NAME} node, live on the bundled test bags: predicted band vs. truth", fontsize=11)
    figure.savefig(path, dpi=110)


def default_domain_id() -> int:
    """``PROMP_DEMO_DOMAIN_ID``, else ``ROS_DOMAIN_ID``, else one of 101..200 derived from the process id."""
    for variable in ("PROMP_DEMO_DOMAIN_ID", "ROS_DOMAIN_ID"):
        if os.environ.get(variable, "").strip():
            return int(os.environ[variable])
    return 101 + os.getpid() % 100


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="The predictor node live on the bundled test bags.")
    parser.add_argument("--bags", default="arm,point", help="comma-separated: arm, point (default both)")
    parser.add_argument("--rate", type=float, default=1.0, help="replay speed-up (default 1: recorded timing)")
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
    results = [run_case(CASES[name], args.out, args.domain_id, args.rate) for name in names]
    figure = args.out / "demo.png"
    plot(results, figure)
    print(f"\nwrote {figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
