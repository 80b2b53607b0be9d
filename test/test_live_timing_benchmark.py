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


def test_duration_z_rms_is_the_rms_of_the_error_over_the_reported_std():
    from live_timing_benchmark import duration_z_rms
    rows = [{**row("x", [1.0, 1.0], [2.2, 2.0], 2.0), "duration_std": [0.1, 0.5]},
            {**row("y", [1.0, 1.0], [3.0, 4.4], 4.0), "duration_std": [0.5, 0.2]}]
    np.testing.assert_allclose(duration_z_rms(rows), [np.sqrt((2.0 ** 2 + 2.0 ** 2) / 2), np.sqrt(2.0 ** 2 / 2)])
    assert duration_z_rms([{**rows[0], "duration_std": [0.0, 0.5]}]) is None      # a fixed duration has no z


# ------------------------------------------------------------ the non-uniform designs of timing_designs.py
@pytest.fixture(scope="module")
def timing_library():
    from test_timing import make_library
    return make_library()


def replay_two_speeds(primitive, basis, first, second, rate=100.0):
    """The primitive's mean with its first half of phase at ``first`` x and its second at ``second`` x its mean
    speed: stamps (T,), values (T, D), the true phase rate x duration (T,)."""
    half = 0.5 * primitive.duration / first
    end = half + 0.5 * primitive.duration / second
    times = np.arange(0.0, end, 1.0 / rate)
    phases = np.where(times < half, times * first, 0.5 * primitive.duration + (times - half) * second)
    values, _ = primitive.trajectory(basis, phases / primitive.duration)
    return times, values, np.where(times < half, first, second)


def fed_by_time(library, design, times, values):
    """Each sample's (observed phase, phase rate, duration), fed by time with ``design``, (T, 3)."""
    from timing_designs import DESIGNS

    from promp_predictor_ros.core.timing import make_timed_predictor

    predictor = make_timed_predictor("library", library)
    estimator, layer = DESIGNS[design]
    if layer is not None:
        predictor = layer(predictor.predictor, **predictor.timing)
    if estimator is not None:
        predictor.estimator = estimator(library, predictor.timing)
    predictions = [predictor.observe(t, y) for t, y in zip(times, values)]
    return np.array([[p.observed_phase, p.phase_rate, p.duration] for p in predictions])


def phase_rates(library, design, times, values):
    """The horizon's phase rate at each sample, fed by time with ``design``."""
    return fed_by_time(library, design, times, values)[:, 1]


@pytest.mark.parametrize("name", ["reach", "wave"])
def test_local_rate_follows_a_slow_down_the_uniform_bank_does_not(timing_library, name):
    primitive = timing_library[name]
    times, values, true_speed = replay_two_speeds(primitive, timing_library.basis, 1.25, 0.8)
    late = slice(int(0.85 * len(times)), int(0.9 * len(times)))
    uniform = phase_rates(timing_library, "bank", times, values)[late] * primitive.duration
    local = phase_rates(timing_library, "local_rate", times, values)[late] * primitive.duration
    assert np.all(np.abs(local - true_speed[late]) < np.abs(uniform - true_speed[late]))


def test_local_rate_at_a_constant_speed_is_the_uniform_one(timing_library):
    primitive = timing_library["reach"]
    times, values, _ = replay_two_speeds(primitive, timing_library.basis, 0.8, 0.8)
    middle = slice(int(0.25 * len(times)), int(0.75 * len(times)))
    uniform = phase_rates(timing_library, "bank", times, values)[middle]
    local = phase_rates(timing_library, "local_rate", times, values)[middle]
    np.testing.assert_allclose(local, uniform, rtol=0.1)


@pytest.mark.parametrize("name", ["reach", "wave"])
@pytest.mark.parametrize("speeds", [(1.25, 0.8), (0.8, 1.25)])
def test_affine_bank_follows_a_change_of_speed_in_the_phase_and_the_duration(timing_library, name, speeds):
    primitive = timing_library[name]
    times, values, _ = replay_two_speeds(primitive, timing_library.basis, *speeds)
    half = 0.5 * primitive.duration / speeds[0]
    true_phase = np.where(times < half, times * speeds[0], 0.5 * primitive.duration + (times - half) * speeds[1])
    true_phase /= primitive.duration
    late = int(0.9 * len(times))
    uniform = fed_by_time(timing_library, "bank", times, values)[late]
    affine = fed_by_time(timing_library, "affine_bank", times, values)[late]
    assert abs(affine[0] - true_phase[late]) < abs(uniform[0] - true_phase[late])
    assert abs(affine[2] - times[-1]) < abs(uniform[2] - times[-1])


# ------------------------------------------------------------ scripts/timing_bounds.py
def test_the_hindsight_fit_recovers_a_scaled_replay_and_is_affine_invariant(timing_library):
    from timing_bounds import affine_residual, hindsight_fits

    primitive = timing_library["wave"]
    duration = primitive.duration * 1.3
    times = np.arange(0.0, duration, 0.01)
    values, _ = primitive.trajectory(timing_library.basis, times / duration)
    seen = times < 0.6 * duration
    fits = hindsight_fits(timing_library, times[seen], 2.0 * values[seen] + 0.5)
    assert min(fits, key=lambda n: fits[n][1].min()) == "wave"
    durations, residuals = fits["wave"]
    assert durations[np.argmin(residuals)] == pytest.approx(duration, rel=0.01)
    assert affine_residual(values, 3.0 * values - 1.0) == pytest.approx(0.0, abs=1e-9)
    other = np.random.default_rng(0).normal(size=values.shape)                   # no affine map of the shape
    assert affine_residual(values, other) > 0.5 * np.sum((other - other.mean(axis=0)) ** 2)


def test_learned_remainder_keeps_the_speed_of_uniformly_scaled_demos(timing_library):
    """Demos that are uniform time scalings of one shape: the remainder keeps the speed so far (beta, alpha ~ 0)."""
    from test_timing import shape
    from timing_designs import learn_remainder

    from promp_predictor_ros.core.timing import make_timed_predictor

    rng = np.random.default_rng(3)
    demos, stamps = {"reach": []}, {"reach": []}
    for _ in range(4):
        length = 2.0 * rng.uniform(0.8, 1.25)
        t = np.linspace(0.0, length, 100)
        demos["reach"].append(shape("reach", t / length, 2))
        stamps["reach"].append(t)
    from promp_predictor_ros.core import ProMPLibrary
    library = ProMPLibrary.train(demos, n_basis=15, timestamps=stamps)
    predictor = make_timed_predictor("library", library)
    alpha, beta = learn_remainder(library, demos, stamps, predictor.predictor.params, predictor.timing)
    assert abs(alpha[0]) < 0.05 and -0.5 < beta[0] <= 0.0
