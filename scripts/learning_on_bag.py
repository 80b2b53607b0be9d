#!/usr/bin/env python3
"""Online learning over a bag's movements: each movement's error at 50 % observed, learning off vs auto.

Every movement between the bag's markers is fed, as the node feeds it (``PredictionSession`` with
the node's defaults, live timing, ``SessionLearning`` deciding at its end and a grown library used
from the next movement on), from a reset; the prediction made at half of its samples is scored
over the rest of it in time (past the horizon, the prediction's end value).

Run: ``.venv/bin/python scripts/learning_on_bag.py [--bag bags/point_repeat --library config/point_library.yaml]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from promp_predictor_ros.bagtools import movements_from_bag
from promp_predictor_ros.core import ProMPLibrary
from promp_predictor_ros.core.learning import LearningMode
from promp_predictor_ros.session import PredictionSession
from promp_predictor_ros.session_learning import SessionLearning

ROOT = Path(__file__).resolve().parent.parent
FRACTION = 0.5


def errors_over(movements, library: ProMPLibrary, mode: LearningMode) -> tuple[list[float], list[str]]:
    """Each movement's mean distance at :data:`FRACTION` observed, and the learning verdicts."""
    session = PredictionSession(library)
    learning = SessionLearning(session, mode)
    errors = []
    for movement in movements:
        learning.before_reset()
        session.reset()
        half = int(FRACTION * (len(movement.stamps) - 1))
        for k, (stamp, row) in enumerate(zip(movement.stamps, movement.values)):
            outcome = session.step(float(stamp), row)
            learning.observe(outcome)
            if k == half:
                mean, _ = outcome.prediction.evaluate_time(movement.stamps[half + 1:] - movement.stamps[0])
                errors.append(float(np.mean(np.linalg.norm(mean - movement.values[half + 1:], axis=1))))
        learning.end_movement("reset")
    return errors, [f"{d.verdict}{' ' + d.primitive if d.primitive else ''}" for d in learning.decisions]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bag", type=Path, default=ROOT / "bags" / "point_repeat")
    parser.add_argument("--topic", default="/tool_tip")
    parser.add_argument("--library", type=Path, default=ROOT / "config" / "point_library.yaml")
    args = parser.parse_args(argv)
    library = ProMPLibrary.load(args.library)
    movements, _ = movements_from_bag(args.bag, args.topic, marker_topic="/movement_markers",
                                      dof_names=library.dof_names)
    print(f"{args.bag.name}: {len(movements)} movements ({', '.join(m.primitive for m in movements)}), library "
          f"{', '.join(library.names)}; mean distance over the rest at {FRACTION:.0%} observed")
    for mode in (LearningMode.OFF, LearningMode.AUTO):
        errors, verdicts = errors_over(movements, library, mode)
        print(f"learning {mode!s:<5}" + "".join(f"{e:>10.4f}" for e in errors)
              + (f"   first/last {errors[0] / errors[-1]:.2f}x; decisions: {', '.join(verdicts)}" if verdicts else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
