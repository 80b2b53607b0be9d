#!/usr/bin/env python3
"""Write test/data/reference_predictions.npz: predictions that pin the core's numerics.

Both methods on a seeded synthetic 3-DoF library, fed a seeded novel movement;
``test/test_reference_predictions.py`` checks that the core still gives them. Rerun
only when a change to the method is meant to change its output, and say so in the commit.

Run: ``.venv/bin/python scripts/make_reference_predictions.py``.
"""

from pathlib import Path

import numpy as np

from promp_predictor_ros.core import ProMPLibrary, make_predictor

OUT = Path(__file__).resolve().parent.parent / "test" / "data" / "reference_predictions.npz"
KEPT_STEPS = (0, 1, 5, 20, 47, 80, 119)


def reference_setup():
    """The library and the movement the reference predictions are made on."""
    rng = np.random.default_rng(2024)
    phase = np.linspace(0.0, 1.0, 120)
    demos = {name: [np.stack([amplitude * np.sin(frequency * phase + d + rng.normal(0, 0.1)) + rng.normal(0, 0.02)
                              for d in range(3)], axis=1) for _ in range(6)]
             for name, frequency, amplitude in (("slow", 2.0, 1.0), ("fast", 5.0, 0.6), ("mid", 3.5, 1.5))}
    library = ProMPLibrary.train(demos, n_basis=15)
    movement = np.stack([1.3 * np.sin(3.0 * phase + d) + 0.4 for d in range(3)], axis=1)
    return library, phase, movement


def predictions(method: str) -> dict:
    library, phase, movement = reference_setup()
    predictor = make_predictor(method, library, horizon=40)
    kept = {}
    for k in range(len(phase)):
        prediction = predictor.update(phase[k], movement[k])
        if k in KEPT_STEPS:
            kept[f"{method}/{k}/mean"] = prediction.mean
            kept[f"{method}/{k}/variance"] = prediction.variance
            kept[f"{method}/{k}/contributions"] = prediction.contributions
            kept[f"{method}/{k}/scale"] = prediction.scale
            kept[f"{method}/{k}/shift"] = prediction.shift
    return kept


if __name__ == "__main__":
    OUT.parent.mkdir(parents=True, exist_ok=True)
    np.savez(OUT, **predictions("library"), **predictions("baseline"))
    print(f"wrote {OUT}")
