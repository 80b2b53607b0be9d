#!/usr/bin/env python3
"""start_mode 'motion': how late the detected start is, and what back-dating it (``start_backdate``) gains.

    .venv/bin/python scripts/motion_start_lag.py [--speeds 0.7,1,1.4]

The bundled test bags, their stamps scaled to replay every movement at each
speed (0.7: slower), are fed sample by sample through a
:class:`~promp_predictor_ros.session.PredictionSession` in start mode
``motion`` with the node's defaults (live timing), once with ``start_backdate``
and once without. The true movements are the bags' marked ones (the first
sample after a ``start:`` marker, at rest, is the true start). Per movement:
the detected start's lag behind the true start, and the mean distance of the
predicted mean over the true remainder in time at 25 / 50 / 75 % of the
movement observed (the prediction after the last sample at or before that
time). ``true start`` is the same predictor started at the true start (what
the markers and ``~/reset`` give). Printed: per bag and speed the mean over the
movements that both sessions took as one movement each (a pause longer than
``rest_time`` splits one; the count says how many of the bag's were scored).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from promp_predictor_ros.bagtools import movements_from_bag, observation_series, read_observations
from promp_predictor_ros.core import ProMPLibrary
from promp_predictor_ros.core.timed_evaluation import score_in_time
from promp_predictor_ros.session import PredictionSession, build_predictor

ROOT = Path(__file__).resolve().parent.parent
#: name: (bag, observation topic, library, units)
BAGS = {
    "arm": ("bags/arm_test", "/joint_states", "config/arm_library.npz", "rad"),
    "point": ("bags/point_test", "/tool_tip", "config/point_library.yaml", "m"),
}
MARKER_TOPIC = "/movement_markers"
FRACTIONS = (0.25, 0.5, 0.75)


def session_predictions(library, stamps, values, start_backdate: bool) -> list:
    """(stamp, movement start, prediction) of every sample a start-mode-motion session predicted."""
    session = PredictionSession(library, start_mode="motion", start_backdate=start_backdate)
    found = []
    for stamp, sample in zip(stamps, values):
        outcome = session.step(stamp, sample)
        if outcome.prediction is not None:
            found.append((stamp, session.movement_start, outcome.prediction))
    return found


def true_start_predictions(library, stamps, values) -> list:
    """(stamp, start, prediction) of the session's predictor fed from the true start."""
    predictor = build_predictor("library", library, PredictionSession(library).predictor_parameters())
    return [(stamp, stamps[0], predictor.observe(stamp - stamps[0], sample)) for stamp, sample in zip(stamps, values)]


def movement_scores(predictions, stamps, values) -> tuple[float, list] | None:
    """Start lag (s) and the mean distance at each fraction of one true movement, from the predictions made in it;
    None when the session did not take it as one movement (missed, or split by a pause of rest_time)."""
    inside = [(stamp, start, p) for stamp, start, p in predictions if stamps[0] <= stamp <= stamps[-1]]
    if len({start for _, start, _ in inside}) != 1:
        return None
    start = inside[0][1]
    errors = []
    for fraction in FRACTIONS:
        cut = stamps[0] + fraction * (stamps[-1] - stamps[0])
        stamp, _, prediction = [made for made in inside if made[0] <= cut][-1]
        later = stamps > stamp
        errors.append(score_in_time(prediction, stamps[later] - start, values[later])["mean_distance"])
    return start - stamps[0], errors


def run(name: str, speed: float) -> dict:
    bag, topic, library_file, _ = BAGS[name]
    library = ProMPLibrary.load(ROOT / library_file)
    _, stamps, values, _ = observation_series(read_observations(ROOT / bag, topic), library.dof_names)
    origin = stamps[0]
    stamps = origin + (stamps - origin) / speed
    movements, _ = movements_from_bag(ROOT / bag, topic, MARKER_TOPIC, dof_names=library.dof_names)
    variants = {"back-dated": session_predictions(library, stamps, values, True),
                "detected": session_predictions(library, stamps, values, False)}
    rows = {"true start": [], "back-dated": [], "detected": []}
    for movement in movements:
        scaled = origin + (movement.stamps - origin) / speed
        scores = {variant: movement_scores(predictions, scaled, movement.values)
                  for variant, predictions in variants.items()}
        if None in scores.values():                                  # scored for all variants or none
            continue
        scores["true start"] = movement_scores(true_start_predictions(library, scaled, movement.values),
                                               scaled, movement.values)
        for variant, score in scores.items():
            rows[variant].append(score)
    return {variant: (np.mean([lag for lag, _ in scores]), np.mean([errors for _, errors in scores], axis=0),
                      len(scores), len(movements))
            for variant, scores in rows.items()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--speeds", default="0.7,1,1.4", help="replay speeds, comma-separated (default 0.7,1,1.4)")
    args = parser.parse_args()
    speeds = [float(s) for s in args.speeds.split(",")]
    fractions = " / ".join(f"{f:.0%}" for f in FRACTIONS)
    print(f"| bag @ speed | start | lag of the start (ms) | mean distance at {fractions} |")
    print("|---|---|---|---|")
    for name, (*_, units) in BAGS.items():
        for speed in speeds:
            for variant, (lag, errors, scored, total) in run(name, speed).items():
                print(f"| {name} @ {speed:g}x ({scored} of {total}) | {variant} | {1e3 * lag:.0f} | "
                      + " / ".join(f"{e:.4f}" for e in errors) + f" {units} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
