"""The learned duration error: leave-one-demo-out, stored in the library (format version 4), in the timing's std."""

import math

import numpy as np
import pytest
import yaml
from test_timing import make_library, replay, shape

from promp_predictor_ros.core import LibraryFormatError, ProMPLibrary, make_predictor
from promp_predictor_ros.core.library import DURATION_ERROR_PHASES
from promp_predictor_ros.core.timing import (
    DURATION_ERROR_LEAST,
    TimedPredictor,
    duration_error_at,
    duration_error_of,
    leave_one_out_duration_errors,
    with_duration_errors,
)

ERRORS = np.linspace(0.02, 0.08, len(DURATION_ERROR_PHASES))


@pytest.fixture(scope="module")
def library():
    return make_library()


def with_errors(library, errors=ERRORS):
    return library.replaced(duration_errors=errors)


def warped_demos(n_demos=5, seed=1):
    """Demos of two primitives whose time runs non-uniformly (z = u^p, p varying), lasting their duration +-15 %."""
    rng = np.random.default_rng(seed)
    demos, stamps = {}, {}
    for name, duration in (("reach", 2.0), ("wave", 3.0)):
        demos[name], stamps[name] = [], []
        for _ in range(n_demos):
            length = duration * rng.uniform(0.85, 1.15)
            t = np.linspace(0.0, length, 100)
            demos[name].append(shape(name, (t / length) ** rng.uniform(0.7, 1.4), 2))
            stamps[name].append(t)
    return demos, stamps


# ------------------------------------------------------------ learning it
def test_the_learned_error_makes_the_z_of_the_duration_rms_one_at_every_phase():
    rng = np.random.default_rng(0)
    key = rng.uniform(0.0, 1.0, 4000)
    std = np.full(key.size, 0.01)
    error = rng.normal(0.0, 0.02 + 0.06 * key)                      # grows with the phase, beyond the std
    learned = duration_error_of(key, error, std)
    half = (DURATION_ERROR_PHASES[1] - DURATION_ERROR_PHASES[0]) / 2
    for phase, c in zip(DURATION_ERROR_PHASES, learned):
        near = np.abs(key - phase) <= half
        assert np.mean(error[near] ** 2 / (std[near] ** 2 + c ** 2)) == pytest.approx(1.0, rel=1e-9)
    assert learned[-1] > 2 * learned[1] > 0
    # a std that already covers the errors needs nothing
    np.testing.assert_array_equal(duration_error_of(key, error, np.full(key.size, 1.0)), 0.0)


def test_phases_with_too_few_estimates_take_the_interpolation_and_none_gives_zeros():
    key = np.r_[np.full(DURATION_ERROR_LEAST, 0.2), np.full(DURATION_ERROR_LEAST, 0.6), 0.9]
    error = np.r_[np.full(DURATION_ERROR_LEAST, 0.03), np.full(DURATION_ERROR_LEAST, 0.07), 5.0]
    learned = duration_error_of(key, error, np.zeros(key.size))
    np.testing.assert_allclose(learned[[2, 6]], [0.03, 0.07])
    np.testing.assert_allclose(learned[4], 0.05)                     # between the two, linear
    np.testing.assert_allclose(learned[[0, 1, 9, 10]], [0.03, 0.03, 0.07, 0.07])   # the one at 0.9 is too few
    np.testing.assert_array_equal(duration_error_of([], [], []), 0.0)


def test_leave_one_out_learns_an_error_from_non_uniformly_timed_demos():
    demos, stamps = warped_demos()
    errors = leave_one_out_duration_errors(demos, stamps, n_basis=15)
    assert errors.shape == DURATION_ERROR_PHASES.shape
    assert np.all(np.isfinite(errors)) and np.all(errors >= 0) and errors.max() > 0.01
    library = with_duration_errors(ProMPLibrary.train(demos, n_basis=15, timestamps=stamps), demos, stamps)
    np.testing.assert_array_equal(library.duration_errors, errors)
    # without 3 demos of a primitive, or without stamps, nothing to learn
    few = {name: group[:2] for name, group in demos.items()}
    np.testing.assert_array_equal(leave_one_out_duration_errors(few, stamps, n_basis=15), 0.0)
    plain = ProMPLibrary.train(demos, n_basis=15)
    assert with_duration_errors(plain, demos, None).duration_errors is None


# ------------------------------------------------------------ using it
def test_the_learned_error_widens_the_duration_std_and_the_band_never_the_mean(library):
    times, values, _ = replay(library, "wave", 0.8)
    raw = TimedPredictor(make_predictor("library", library))
    learned = TimedPredictor(make_predictor("library", with_errors(library)))
    widened = False
    for t, y in zip(times, values):
        a, b = raw.observe(t, y), learned.observe(t, y)
        for field in ("mean", "time", "contributions", "duration", "phase_rate", "speed"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
        error = duration_error_at(tuple(ERRORS), t / learned.estimator.estimate()[0])
        assert b.duration_std == pytest.approx(math.hypot(a.duration_std, error * a.duration), rel=1e-12)
        assert np.all(b.variance >= a.variance - 1e-15)
        ahead = [0.5 * (t + b.duration), b.duration]
        assert np.all(b.evaluate_time(ahead)[1] >= a.evaluate_time(ahead)[1] - 1e-15)
        widened |= bool(np.any(b.variance > a.variance * (1 + 1e-6)))
    assert widened


def test_a_fixed_duration_and_the_baseline_ignore_it(library):
    times, values, _ = replay(library, "reach", 1.2)
    for method, timing in (("library", {"duration": 2.0}), ("baseline", {})):
        raw = TimedPredictor(make_predictor(method, library), **timing)
        learned = TimedPredictor(make_predictor(method, with_errors(library)), **timing)
        for t, y in zip(times[:80], values[:80]):
            a, b = raw.observe(t, y), learned.observe(t, y)
            np.testing.assert_array_equal(a.variance, b.variance)
            assert a.duration_std == b.duration_std


def test_duration_error_at_interpolates_the_phases():
    for phase in (-0.5, 0.0, 0.07, 0.5, 0.93, 1.0, 3.0):
        assert duration_error_at(tuple(ERRORS), phase) == pytest.approx(np.interp(phase, DURATION_ERROR_PHASES, ERRORS))


# ------------------------------------------------------------ the file (format version 4)
@pytest.mark.parametrize("suffix", [".npz", ".yaml"])
def test_the_duration_errors_round_trip_and_are_optional(library, tmp_path, suffix):
    loaded = ProMPLibrary.load(with_errors(library).save(tmp_path / f"lib{suffix}"))
    np.testing.assert_array_equal(loaded.duration_errors, ERRORS)
    assert ProMPLibrary.load(library.save(tmp_path / f"plain{suffix}")).duration_errors is None
    grown = loaded.add_demonstration("reach", replay(library, "reach", 1.0)[1], replay(library, "reach", 1.0)[0])
    np.testing.assert_array_equal(grown.duration_errors, ERRORS)


def test_a_version_3_file_loads_without_them_and_may_not_have_them(library, tmp_path):
    content = {k: np.asarray(v) for k, v in library.to_dict().items()}
    content["format_version"] = np.asarray(3)
    np.savez(tmp_path / "v3.npz", **content)
    assert ProMPLibrary.load(tmp_path / "v3.npz").duration_errors is None
    np.savez(tmp_path / "odd.npz", **content, duration_errors=ERRORS)
    with pytest.raises(LibraryFormatError, match="odd.npz: field 'duration_errors': not a field of format version 3"):
        ProMPLibrary.load(tmp_path / "odd.npz")


@pytest.mark.parametrize("bad, match", [(np.ones(3), "shape"), (-ERRORS, "finite and in"),
                                        (np.full(len(ERRORS), np.nan), "finite and in")])
def test_bad_duration_errors_are_refused(library, tmp_path, bad, match):
    with pytest.raises(ValueError, match=match):
        with_errors(library, bad)
    with_errors(library).save(tmp_path / "lib.yaml")
    document = yaml.safe_load((tmp_path / "lib.yaml").read_text())
    document["duration_errors"] = bad.tolist()
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(document))
    with pytest.raises(LibraryFormatError, match=f"bad.yaml: field 'duration_errors': .*{match}"):
        ProMPLibrary.load(tmp_path / "bad.yaml")


def test_the_calibration_spread_keeps_the_duration_errors():
    from promp_predictor_ros.core.calibration import with_calibration_spreads

    demos, _ = warped_demos(n_demos=3)
    library = with_errors(ProMPLibrary.train(demos, n_basis=10))
    spread = with_calibration_spreads(library, demos, methods=("library",))
    assert "library" in spread.calibration_spreads
    np.testing.assert_array_equal(spread.duration_errors, ERRORS)


def test_learning_the_duration_errors_keeps_both_calibration_spreads():
    from promp_predictor_ros.core.calibration import with_calibration_spreads

    demos, stamps = warped_demos(n_demos=3)
    spread = with_calibration_spreads(ProMPLibrary.train(demos, n_basis=10, timestamps=stamps), demos, stamps,
                                      methods=("library",))
    assert "library" in spread.live_calibration_spreads
    learned = with_duration_errors(spread, demos, stamps)
    for name in ("calibration_spreads", "live_calibration_spreads"):
        kept = getattr(learned, name)
        assert kept.keys() == getattr(spread, name).keys()
        for method, value in kept.items():
            np.testing.assert_array_equal(value, getattr(spread, name)[method])


def test_a_replaced_library_keeps_what_is_not_replaced_and_refuses_unknown_fields(library):
    learned = with_errors(library)
    assert learned.primitives == library.primitives and learned.basis is library.basis
    np.testing.assert_array_equal(learned.replaced(primitives=library.primitives[:1]).duration_errors, ERRORS)
    assert learned.replaced(duration_errors=None).duration_errors is None
    with pytest.raises(TypeError, match="unknown library field"):
        library.replaced(spreads={})
