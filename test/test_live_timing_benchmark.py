"""scripts/live_timing_benchmark.py: the summary of live vs true timing per group."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
from live_timing_benchmark import summary, table  # noqa: E402


def row(name, distances, durations, true_duration):
    return {"movement": name, "mean_distance": distances, "crps": distances, "coverage": {"2": [0.9, 0.9]},
            "duration": durations, "true_duration": true_duration}


def test_summary_gives_geomean_ratio_of_means_and_the_worst_movements_own_errors():
    report = {
        "data": "lasa", "library": {"a": [2.0, 0.1]}, "fractions": [0.25, 0.5], "groups": ["g"],
        "timing_parameters": {"timing_memory": 0.3},
        "results": {
            "library/true/g": [row("x", [1.0, 4.0], [2.0, 2.0], 2.0), row("y", [0.5, 2.0], [4.0, 4.0], 4.0)],
            "library/live/g": [row("x", [2.0, 2.0], [2.2, 2.0], 2.0), row("y", [2.0, 2.0], [3.0, 4.4], 4.0)]}}
    entry = summary(report)["g/library"]["live_ratio"]
    np.testing.assert_allclose(entry["geometric_mean"], [np.sqrt(2.0 * 4.0), np.sqrt(0.5 * 1.0)])
    np.testing.assert_allclose(entry["of_means"], [4.0 / 1.5, 4.0 / 6.0])
    assert entry["worst_movement"] == ["y", "y"] and entry["worst"] == [4.0, 1.0]
    assert entry["worst_true"] == [0.5, 2.0] and entry["worst_live"] == [2.0, 2.0]
    assert entry["median_true"] == [0.75, 3.0]
    assert entry["worst_duration_error"] == pytest.approx([-0.25, 0.1])
    text = table(report)
    assert "worst 4 / 1 (y, y)" in text and "duration error -25.0 / +10.0 %" in text
