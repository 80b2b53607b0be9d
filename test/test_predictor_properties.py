"""Parameter validation, input errors, and properties that must hold for any finite input."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from promp_predictor_ros.core import PARAMETERS, ProMPLibrary, make_predictor, parameter_defaults
from promp_predictor_ros.core.predictors import OutOfRangeError

#: The library method's tests run with both kernels (numpy and compiled).
pytestmark = pytest.mark.usefixtures("each_kernel")

PHASE = np.linspace(0, 1, 60)


def make_library(n_dofs=2):
    rng = np.random.default_rng(11)
    demos = {name: [np.stack([np.sin(f * PHASE + rng.normal(0, .1)) * (d + 1) for d in range(n_dofs)], 1)
                    for _ in range(5)] for name, f in (("slow", 2.0), ("fast", 6.0), ("mid", 4.0))}
    return ProMPLibrary.train(demos, n_basis=12)


LIBRARY = make_library()


@pytest.mark.parametrize("method", ["library", "baseline"])
def test_every_parameter_range_is_enforced_with_its_name(method):
    for spec in PARAMETERS[method]:
        make_predictor(method, LIBRARY, **{spec.name: spec.default})
        bad = spec.high * 2 + 1
        with pytest.raises(ValueError, match=rf"parameter '{spec.name}' must be in .*got {bad!r}"):
            make_predictor(method, LIBRARY, **{spec.name: bad})
        with pytest.raises(ValueError, match=rf"parameter '{spec.name}'"):
            make_predictor(method, LIBRARY, **{spec.name: "abc"})


def test_a_switch_takes_booleans_and_zero_or_one_and_nothing_else():
    spec = next(spec for spec in PARAMETERS["library"] if spec.boolean)
    assert [spec.validate(v) for v in (True, False, 1, 0, 1.0, 0.0)] == [True, False, True, False, True, False]
    for bad in (0.5, 2, "on", None):
        with pytest.raises(ValueError, match=rf"parameter '{spec.name}' must be in \{{false, true\}}"):
            spec.validate(bad)


def test_open_lower_bounds_and_unknown_names():
    with pytest.raises(ValueError, match=r"parameter 'forgetting_factor' must be in \[0.5, 1\], got 0.4"):
        make_predictor("library", LIBRARY, forgetting_factor=0.4)
    with pytest.raises(ValueError, match=r"unknown parameter 'forgetting_factor' for method 'baseline'"):
        make_predictor("baseline", LIBRARY, forgetting_factor=0.9)
    with pytest.raises(ValueError, match=r"unknown method 'dmp'"):
        make_predictor("dmp", LIBRARY)
    with pytest.raises(ValueError, match=r"parameter 'horizon' must be an integer"):
        make_predictor("library", LIBRARY, horizon=10.5)


def test_configure_is_all_or_nothing():
    predictor = make_predictor("library", LIBRARY)
    predictor.update(0.1, [0.1, 0.2])
    with pytest.raises(ValueError, match="approach_decay"):
        predictor.configure(noise_growth=3.0, approach_decay=-1.0)
    assert predictor.params["noise_growth"] == parameter_defaults("library")["noise_growth"]
    predictor.configure(noise_growth=3.0, horizon=20)
    assert predictor.update(0.2, [0.1, 0.2]).mean.shape == (20, 2)


@pytest.mark.parametrize("method", ["library", "baseline"])
def test_bad_samples_are_refused_with_a_reason_and_change_nothing(method):
    predictor = make_predictor(method, LIBRARY)
    before = predictor.update(0.3, [0.5, 0.5])
    with pytest.raises(ValueError, match="observation contains NaN or Inf"):
        predictor.update(0.35, [np.nan, 0.5])
    with pytest.raises(ValueError, match="observation has 3 values, the library has 2 DoFs"):
        predictor.update(0.35, [0.5, 0.5, 0.5])
    with pytest.raises(ValueError, match="phase went backwards"):
        predictor.update(0.2, [0.5, 0.5])
    with pytest.raises(ValueError, match="phase must be finite"):
        predictor.update(float("inf"), [0.5, 0.5])
    assert predictor.n_observations == 1 and predictor.last_phase == before.observed_phase
    predictor.reset()
    assert predictor.update(0.0, [0.0, 0.0]).n_observations == 1


def test_covariances_stay_symmetric_psd_over_ten_thousand_updates():
    library = make_library(n_dofs=1)
    for method in ("library", "baseline"):
        predictor = make_predictor(method, library)
        rng = np.random.default_rng(0)
        n_updates = 10_000 if method == "library" else 600
        phases = np.linspace(0.0, 1.2, n_updates)
        values = np.sin(5 * phases) + rng.normal(0, 0.05, n_updates)
        for k in range(n_updates):
            prediction = predictor.update(phases[k], [values[k]])
            if k % 500 == 0 or k == n_updates - 1:
                cov = prediction.weight_covariance
                np.testing.assert_allclose(cov, np.swapaxes(cov, 1, 2), atol=1e-12)
                assert np.linalg.eigvalsh(cov).min() > -1e-9 * max(1.0, np.abs(cov).max())
                assert np.all(prediction.variance > 0) and np.all(np.isfinite(prediction.mean))


finite = st.floats(allow_nan=False, allow_infinity=False)
MAX_DEVIATION = next(spec for spec in PARAMETERS["library"] if spec.name == "max_deviation")


@settings(max_examples=40, deadline=None)
@given(method=st.sampled_from(["library", "baseline"]),
       max_deviation=st.sampled_from([MAX_DEVIATION.low, MAX_DEVIATION.default, MAX_DEVIATION.high]),
       steps=st.lists(st.tuples(st.floats(min_value=0.0, max_value=0.2), finite, finite), min_size=1, max_size=25))
def test_no_nan_and_nonnegative_variance_for_any_finite_input(method, max_deviation, steps):
    """Any finite sample is either refused as beyond max_deviation (and changes nothing) or predicted from."""
    predictor = make_predictor(method, LIBRARY, max_deviation=max_deviation)
    trajectories = np.einsum("tm,ndm->ntd", LIBRARY.basis(np.linspace(0, 1, 201)), LIBRARY.stacked_means())
    lowest, highest = trajectories.min(axis=(0, 1)), trajectories.max(axis=(0, 1))
    margin = max_deviation * (highest - lowest)
    phase = 0.0
    for step, a, b in steps:
        phase += step
        y = np.array([a, b])
        if ((y < lowest - margin) | (y > highest + margin)).any():
            n_observations = predictor.n_observations
            with pytest.raises(OutOfRangeError, match="more than max_deviation"):
                predictor.update(phase, y)
            assert predictor.n_observations == n_observations
            continue
        prediction = predictor.update(phase, y)
        assert np.all(np.isfinite(prediction.mean)) and np.all(np.isfinite(prediction.variance))
        assert np.all(prediction.variance >= 0)
        assert np.isfinite(prediction.contributions).all() and prediction.contributions.sum() == pytest.approx(1)


def parameter_values(spec):
    """Every valid value of a parameter (integers capped at 300 to keep the horizon small)."""
    if spec.boolean:
        return st.booleans()
    if spec.integer:
        return st.integers(spec.low, min(spec.high, 300))
    return st.floats(spec.low, spec.high, exclude_min=spec.low_open)


@settings(max_examples=25, deadline=None)
@given(params=st.fixed_dictionaries({spec.name: parameter_values(spec) for spec in PARAMETERS["library"]}))
def test_any_valid_parameters_give_finite_predictions(params):
    predictor = make_predictor("library", LIBRARY, **params)
    for phase in np.linspace(0, 0.8, 30):
        prediction = predictor.update(phase, [0.5 * np.sin(3 * phase), 0.5 * np.cos(3 * phase)])   # inside the library
    assert np.all(np.isfinite(prediction.mean)) and np.all(prediction.variance >= 0)
