"""scripts/demo.py's figure and its wait for the node, on synthetic inputs (``make demo`` itself runs minutes)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.patches import Ellipse

from promp_predictor_ros.core import Method

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
import demo  # noqa: E402


def shown(name: str, novel: bool, plane: bool, fraction: float = 0.5) -> "demo.ShownMovement":
    """A movement of ``D`` DoFs (7 over time, 3 in the plane) with a prediction of each method offset from the truth."""
    dofs = ("x", "y", "z") if plane else tuple(f"joint{j + 1}" for j in range(7))
    time = np.linspace(0.0, 2.5, 251)
    values = np.column_stack([np.sin(2 * np.pi * time / 2.5 + j) for j in range(len(dofs))])
    horizon = np.linspace(0.0, 2.5, 100)
    predictions = {}
    for offset, method in enumerate(Method):
        mean = np.column_stack([np.sin(2 * np.pi * horizon / 2.5 + j) + 0.1 * offset for j in range(len(dofs))])
        predictions[method] = demo.ShownPrediction(horizon, mean, mean - 0.2, mean + 0.2)
    return demo.ShownMovement("bags/point_test" if plane else "bags/arm_test", name, novel, time, values, dofs,
                              "m" if plane else "rad", plane, fraction, observed=125, predictions=predictions)


def visible_axes(figure):
    return [ax for row in figure.subfigs for sub in row.subfigs for ax in sub.axes if ax.get_visible()]


def test_the_figure_shows_every_arm_dof_and_the_pen_plane_with_both_methods_and_the_observed_fraction(tmp_path):
    rows = [[shown("reach", False, False)], [shown("reach_and_wave", True, False)],
            [shown("circle", False, True), shown("circle_large", True, True)]]
    figure = demo.plot(rows, tmp_path / "demo.png")
    assert (tmp_path / "demo.png").stat().st_size > 10_000
    titles = [sub.get_suptitle() for row in figure.subfigs for sub in row.subfigs]
    assert titles == ["bags/arm_test: 'reach' (in the library), 50 % observed",
                      "bags/arm_test: 'reach_and_wave' (novel), 50 % observed",
                      "bags/point_test: 'circle' (in the library), 50 % observed",
                      "bags/point_test: 'circle_large' (novel), 50 % observed"]
    axes = visible_axes(figure)
    assert [ax.get_title() for ax in axes] == 2 * [f"joint{j + 1} (rad)" for j in range(7)] + 2 * ["x-y plane (m)"]
    colors = {color for color, _ in demo.METHOD_STYLES.values()}
    for ax in axes[:14]:                      # per DoF: a band per method, the truth and the observed part
        assert len([c for c in ax.collections if isinstance(c, PolyCollection)]) == len(Method)
        assert {line.get_color() for line in ax.lines} >= colors | {"black"}
    for ax in axes[14:]:                      # in the plane: each method's mean and its band as ellipses
        assert {line.get_color() for line in ax.lines} >= colors | {"black"}
        assert len({p.get_facecolor()[:3] for p in ax.patches if isinstance(p, Ellipse)}) == len(Method)
    assert "50 % of each movement observed" in figure.get_suptitle()
    legend = [text.get_text() for text in figure.legends[0].get_texts()]
    assert all(any(label in entry for entry in legend) for _, label in demo.METHOD_STYLES.values())


def test_the_truth_and_the_observed_part_are_drawn_where_they_are(tmp_path):
    movement = shown("reach", False, False, fraction=0.25)
    figure = demo.plot([[movement]], tmp_path / "demo.png")
    ax = visible_axes(figure)[0]
    truth, observed = (line for line in ax.lines if line.get_color() == "black")
    assert np.array_equal(truth.get_xdata(), movement.time)
    assert np.array_equal(observed.get_ydata(), movement.values[:movement.observed + 1, 0])
    assert "25 % observed" in figure.subfigs[0].subfigs[0].get_suptitle()


def test_wait_until_up_returns_the_start_up_line_and_stops_on_a_node_that_died(tmp_path):
    log = tmp_path / "node.log"
    line = f"[INFO] [1.0] {demo.START_UP_LINE}lib.npz: 3 primitives (compiled kernel)"
    with open(log, "w") as stream:
        node = subprocess.Popen([sys.executable, "-c", f"import time; print({line!r}, flush=True); time.sleep(30)"],
                                stdout=stream)
    try:
        assert demo.wait_until_up(node, log, timeout=20) == line
    finally:
        node.kill()
        node.wait()
    with open(log, "w") as stream:
        dead = subprocess.Popen([sys.executable, "-c", "raise SystemExit(2)"], stdout=stream)
    with pytest.raises(SystemExit, match="exited with status 2 at start-up"):
        demo.wait_until_up(dead, log, timeout=20)


def test_remainder_scores_hold_the_prediction_at_its_end_past_the_horizon():
    horizon = np.linspace(0.0, 1.0, 11)
    times = 2.0 * horizon                                    # the prediction's time map: it ends at 2 s
    mean = np.column_stack([horizon, 2 * horizon])
    variance = np.full_like(mean, 0.01)
    stamps = np.linspace(0.0, 3.0, 31)                       # the movement lasts 3 s, the prediction 2 s
    truth = np.column_stack([np.minimum(stamps / 2, 1.0), np.minimum(stamps, 2.0)])
    scores = demo.remainder_errors(mean, variance, times, stamps, truth, observed=9, start=0.0)
    assert scores["dist"] == pytest.approx(0.0, abs=1e-12) and scores["mahal"] == pytest.approx(0.0, abs=1e-10)
    assert scores["cov2"] == 1.0 and scores["crps"] == pytest.approx(0.1 * (np.sqrt(2) - 1) / np.sqrt(np.pi))
    late = demo.remainder_errors(mean, variance, times, stamps, truth + 0.5, observed=9, start=0.0)
    assert late["dist"] == pytest.approx(0.5 * np.sqrt(2)) and late["cov2"] == 0.0


def test_both_methods_are_fed_by_time_live_and_with_the_true_phase(capsys):
    from promp_predictor_ros.bagtools import movements_from_bag
    from promp_predictor_ros.core import ProMPLibrary

    case = demo.CASES["point"]
    library = ProMPLibrary.load(case.library)
    movements, _ = movements_from_bag(case.bag, case.topic, marker_topic=demo.MARKER_TOPIC,
                                      dof_names=library.dof_names)
    chosen = [movements[0], movements[-1]]                   # circle at 1x (in the library), square (novel)
    rows = demo.timed_scores(case, library, chosen)
    assert [(row["movement"].split()[0], row["novel"]) for row in rows] == [("circle", False), ("square", True)]
    for row in rows:
        assert set(row["scores"]) == {(method, timing) for method in Method for timing in demo.TIMINGS}
        for method in Method:
            true, live = row["scores"][method, "true"], row["scores"][method, "live"]
            assert true["duration"] == [pytest.approx(true["true_duration"])] * len(demo.FRACTIONS)
            assert all(abs(d / live["true_duration"] - 1) < 0.5 for d in live["duration"])
            assert all(0.0 <= c <= 1.0 for c in live["coverage"]["2"]) and min(live["crps"]) > 0
    demo.print_timed_table(case, rows)
    out = capsys.readouterr().out
    assert "durerr@50%" in out and "true@75%" in out and "mean in library" in out and "mean novel" in out
