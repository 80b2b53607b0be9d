"""The core never fails on finite input (issue 11).

Samples beyond the plausibility bound ``max_deviation`` are refused; every other
finite sample gives a finite prediction with symmetric positive semi-definite
covariance blocks; a refused sample or a failed update leaves the predictor
exactly as a twin that never saw it; phases up to 1 + the largest ``overrun``
work in both kernels and the baseline.
"""

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from promp_predictor_ros.core import PARAMETERS, ProMP, ProMPLibrary, RBFBasis, make_predictor
from promp_predictor_ros.core.library_method import KERNELS, Kernel, LibraryArrays, LibraryModel, LibraryState
from promp_predictor_ros.core.parameters import Method, validate_parameters
from promp_predictor_ros.core.predictors import PHASE_LIMIT, OutOfRangeError
from promp_predictor_ros.session import NUMERIC_PARAMETERS

ARM_LIBRARY = Path(__file__).resolve().parent.parent / "config" / "arm_library.npz"
#: Every way an update runs: the library method with each kernel, and the baseline.
RUNS = [("library", "numpy"), ("library", "compiled"), ("baseline", None)]
RUN_IDS = ["library-numpy", "library-compiled", "baseline"]
MAX_DEVIATION = next(spec for spec in PARAMETERS["library"] if spec.name == "max_deviation")
#: The last phase a session feeds a predictor: 1 + the largest overrun it accepts.
LARGEST_PHASE = 1.0 + NUMERIC_PARAMETERS["overrun"].high
PREDICTION_FIELDS = ("mean", "variance", "contributions", "scale", "shift", "weight_mean", "weight_covariance",
                     "observed_phase", "n_observations", "chosen")


def small_library(n_dofs=2, seed=3):
    rng = np.random.default_rng(seed)
    phase = np.linspace(0.0, 1.0, 60)
    demos = {f"p{n}": [np.stack([rng.uniform(0.5, 2.0) * np.sin(rng.uniform(1, 7) * phase + d)
                                 + rng.normal(0, 0.05, phase.size) for d in range(n_dofs)], axis=1)
                       for _ in range(4)]
             for n in range(3)}
    return ProMPLibrary.train(demos, n_basis=10)


LIBRARY = small_library()


def predictor_for(method, kernel, library=LIBRARY, **params):
    """The predictor of ``method`` (with ``kernel`` for the library method), with those ``params`` it has."""
    params = {name: value for name, value in params.items() if name in {spec.name for spec in PARAMETERS[method]}}
    if method == "library":
        return make_predictor(method, library, kernel=kernel, **params)
    return make_predictor(method, library, **params)


def plausible_interval(library, max_deviation):
    """The bound computed here from its definition: the mean trajectories' values widened by max_deviation ranges."""
    trajectories = np.einsum("tm,ndm->ntd", library.basis(np.linspace(0.0, 1.0, 201)), library.stacked_means())
    lowest, highest = trajectories.min(axis=(0, 1)), trajectories.max(axis=(0, 1))
    span = highest - lowest
    margin = max_deviation * np.where(span > 0, span, 1.0)
    return lowest - margin, highest + margin


def assert_sane(prediction, where):
    """Finite outputs, non-negative variances, symmetric positive semi-definite covariance blocks."""
    for field in ("mean", "variance", "contributions", "scale", "shift", "weight_mean", "weight_covariance"):
        assert np.isfinite(getattr(prediction, field)).all(), f"{field} not finite at {where}"
    assert (prediction.variance >= 0).all(), where
    assert prediction.contributions.sum() == pytest.approx(1.0), where
    blocks = prediction.weight_covariance
    scale = np.abs(blocks).max(axis=(1, 2))
    np.testing.assert_allclose(blocks, np.swapaxes(blocks, 1, 2), rtol=0, atol=1e-12 * scale.max(), err_msg=where)
    smallest = np.linalg.eigvalsh(blocks).min(axis=1)
    assert (smallest >= -1e-9 * scale).all(), f"covariance block not PSD at {where}: {smallest / scale}"


def assert_identical(actual, expected, where):
    """Two predictions equal bit for bit."""
    for field in PREDICTION_FIELDS:
        np.testing.assert_array_equal(getattr(actual, field), getattr(expected, field), err_msg=f"{field} at {where}")


def assert_same_predictor(subject, twin, where):
    """Everything the next update depends on is equal bit for bit (and so is the next prediction)."""
    assert (subject.last_phase, subject.n_observations) == (twin.last_phase, twin.n_observations), where
    if subject.method == "library":
        for field, array in subject.state._asdict().items():
            np.testing.assert_array_equal(array, getattr(twin.state, field), err_msg=f"state.{field} at {where}")


def movement_value(phase, n_dofs):
    return np.sin(3.0 * phase + np.arange(n_dofs))


SPIKES = st.sampled_from(["none", "none", "none", "+1e9", "-1e9", "1e300", "-1e300", "just inside", "just beyond"])


@pytest.mark.parametrize(("method", "kernel"), RUNS, ids=RUN_IDS)
@settings(max_examples=25, deadline=None)
@given(steps=st.lists(st.tuples(st.floats(0.0, 0.1), SPIKES, st.integers(0, 1), st.floats(-0.05, 0.05)),
                      min_size=1, max_size=40),
       max_deviation=st.sampled_from([MAX_DEVIATION.default, MAX_DEVIATION.high]))
def test_spikes_are_refused_beyond_the_bound_and_harmless_within(method, kernel, steps, max_deviation):
    """Noisy samples with spikes of 1e9 and 1e300: refused exactly beyond max_deviation (the default, and its
    upper bound, which lets 1e9 through), harmless within it, and a refused sample changes nothing."""
    subject = predictor_for(method, kernel, max_deviation=max_deviation)
    twin = predictor_for(method, kernel, max_deviation=max_deviation)       # never sees a refused sample
    lowest, highest = plausible_interval(LIBRARY, max_deviation)
    phase = 0.0
    for k, (step, spike, dof, noise) in enumerate(steps):
        phase += step
        y = movement_value(phase, 2) + noise
        if spike in ("+1e9", "-1e9", "1e300", "-1e300"):
            y[dof] = float(spike)
        elif spike == "just inside":
            y[dof] = highest[dof] - 1e-6 * (highest[dof] - lowest[dof])
        elif spike == "just beyond":
            y[dof] = lowest[dof] - 1e-6 * (highest[dof] - lowest[dof])
        where = f"sample {k} ({spike} on DoF {dof}, max_deviation {max_deviation:g})"
        if not ((lowest <= y) & (y <= highest)).all():
            with pytest.raises(OutOfRangeError, match=rf"observation of DoF {dof} \('dof{dof}'\) is .*"
                                                      + re.escape(f"more than max_deviation={max_deviation:g} ranges")):
                subject.update(phase, y)
            assert_same_predictor(subject, twin, where)
            continue
        prediction = subject.update(phase, y)
        assert_identical(prediction, twin.update(phase, y), where)
        assert_sane(prediction, where)


#: The parameters that make the conditioning of Eq. 15 hardest: the least noise there is.
LEAST_NOISE = dict(observation_noise=1e-4, noise_base=1e-4)


@pytest.mark.parametrize("params", [{}, LEAST_NOISE], ids=["defaults", "least-noise"])
@pytest.mark.parametrize(("kernel", "n_updates"), [("numpy", 1500), ("compiled", 6000)])
def test_library_method_stays_sane_over_a_long_stream_with_spikes(kernel, n_updates, params):
    """The arm library (7 DoFs, 25 basis functions) over movements with 2 % spikes of +-1e9 and up to the
    largest max_deviation (about 1e9 ranges), 0.2 % of 1e300 (beyond it), through the last phase a session feeds.

    Without the bound on the jitter of Eq. 15 (MIN_NOISE_RATIO), the least noise gives LinAlgErrors and
    covariance blocks with eigenvalues of -7 times their largest entry here.
    """
    library = ProMPLibrary.load(ARM_LIBRARY)
    predictor = make_predictor("library", library, kernel=kernel, max_deviation=MAX_DEVIATION.high, **params)
    bounds = plausible_interval(library, MAX_DEVIATION.high)
    rng = np.random.default_rng(7)
    n_dofs = library.n_dofs
    refused = accepted_spikes = 0
    per_movement = n_updates // 3
    for movement in range(3):
        predictor.reset()
        phases = np.linspace(0.0, 1.3 if movement < 2 else LARGEST_PHASE, per_movement)
        for k, phase in enumerate(phases):
            y = 0.5 * movement_value(phase, n_dofs) + rng.normal(0, 0.01, n_dofs)
            draw, dof = rng.random(), rng.integers(n_dofs)
            if draw < 0.01:
                y[dof] = rng.choice([-1e9, 1e9])
            elif draw < 0.02:
                y[dof] = bounds[rng.integers(2)][dof] * rng.uniform(0.5, 0.999)
            elif draw < 0.022:
                y[dof] = 1e300
            beyond = not ((bounds[0] <= y) & (y <= bounds[1])).all()
            try:
                prediction = predictor.update(phase, y)
            except OutOfRangeError:
                assert beyond
                refused += 1
                continue
            assert not beyond
            spike = np.abs(y).max() > 1e3
            accepted_spikes += spike
            assert np.isfinite(prediction.mean).all() and np.isfinite(prediction.variance).all()
            if k % 25 == 0 or spike:
                assert_sane(prediction, f"movement {movement}, sample {k}")
    assert refused > 0 and accepted_spikes > 0


@pytest.mark.parametrize("params", [{}, LEAST_NOISE], ids=["defaults", "least-noise"])
def test_baseline_stays_sane_over_a_stream_with_spikes(params):
    """Its cost grows with the samples: one movement of 300 through the last phase a session feeds."""
    predictor = predictor_for("baseline", None, max_deviation=MAX_DEVIATION.high, **params)
    bounds = plausible_interval(LIBRARY, MAX_DEVIATION.high)
    rng = np.random.default_rng(8)
    for k, phase in enumerate(np.linspace(0.0, LARGEST_PHASE, 300)):
        y = movement_value(phase, 2) + rng.normal(0, 0.01, 2)
        if k % 10 == 5:                                    # +-1e9, and up to the bound (about 1e9 ranges)
            dof = rng.integers(2)
            y[dof] = rng.choice([-1e9, 1e9]) if k % 20 == 5 else bounds[rng.integers(2)][dof] * rng.uniform(0.5, 0.999)
        assert_sane(predictor.update(phase, y), f"sample {k}")


@pytest.mark.parametrize(("method", "kernel"), RUNS, ids=RUN_IDS)
def test_refusal_names_the_dof_and_the_bound_and_configure_moves_the_bound(method, kernel):
    library = small_library(n_dofs=3)
    predictor = predictor_for(method, kernel, library)
    lowest, highest = plausible_interval(library, MAX_DEVIATION.default)
    predictor.update(0.1, movement_value(0.1, 3))
    y = movement_value(0.2, 3)
    y[2] = highest[2] * 1.001
    with pytest.raises(OutOfRangeError) as refusal:
        predictor.update(0.2, y)
    assert str(refusal.value).startswith(f"observation of DoF 2 ('dof2') is {y[2]:.6g}, more than max_deviation="
                                         f"{MAX_DEVIATION.default:g} ranges")
    assert str(refusal.value).endswith(f"the bound is [{lowest[2]:.6g}, {highest[2]:.6g}]")
    assert isinstance(refusal.value, ValueError) and predictor.n_observations == 1
    predictor.configure(max_deviation=2 * MAX_DEVIATION.default)
    assert predictor.update(0.2, y).n_observations == 2
    predictor.configure(max_deviation=0)
    with pytest.raises(OutOfRangeError, match="more than max_deviation=0 ranges"):
        predictor.update(0.3, y)


def test_refusals_come_before_any_change_and_phases_are_bounded():
    for method, kernel in RUNS:
        predictor = predictor_for(method, kernel)
        predictor.update(0.0, movement_value(0.0, 2))
        assert predictor.update(PHASE_LIMIT, movement_value(0.0, 2)).observed_phase == PHASE_LIMIT
        with pytest.raises(ValueError, match=r"phase must be within \+-1e\+06, got 1e\+07"):
            predictor.update(1e7, movement_value(0.0, 2))
        assert predictor.n_observations == 2


@pytest.mark.parametrize(("method", "kernel"), RUNS, ids=RUN_IDS)
@pytest.mark.parametrize("params", [{}, dict(continuity_weight=0.0, fit_forgetting_factor=0.5, approach_decay=1000.0,
                                             noise_growth=1000.0, observation_noise=1e-4)], ids=["defaults", "extreme"])
def test_phases_up_to_one_plus_the_largest_overrun(method, kernel, params):
    """Issue 11, finding 2: with overrun 10 a sample at phase 10.31 made the compiled kernel raise and the numpy one
    return NaN (the approach coefficients of Eq. 12 underflowed at every center)."""
    predictor = predictor_for(method, kernel, **params)
    phases = np.concatenate([np.linspace(0.0, 1.0, 100), np.linspace(1.0, LARGEST_PHASE, 120)[1:], [LARGEST_PHASE]])
    phases = np.sort(np.append(phases, 10.31))
    for k, phase in enumerate(phases):
        prediction = predictor.update(phase, movement_value(min(phase, 1.0), 2))
        if k % 10 == 0 or phase >= 10.3:
            assert_sane(prediction, f"phase {phase}")


def test_far_past_the_end_the_fit_falls_back_to_its_prior():
    """With continuity_weight 0 nothing informs the shift far past the last center; forgetting wears its
    information to 0 (phase 30 at fit_forgetting_factor 0.5), and (u, v) is the fit's prior (1, 0)."""
    for kernel in ("numpy", "compiled"):
        predictor = make_predictor("library", LIBRARY, kernel=kernel, continuity_weight=0.0,
                                   fit_forgetting_factor=0.5)
        for phase in np.linspace(0.0, 30.0, 600):
            prediction = predictor.update(phase, movement_value(min(phase, 1.0), 2))
        assert predictor.state.fit_information[..., 1, 1].max() == 0.0
        assert_sane(prediction, kernel)
        np.testing.assert_allclose(prediction.scale, 1.0, atol=1e-6)
        np.testing.assert_allclose(prediction.shift, 0.0, atol=1e-6)


@pytest.mark.parametrize("failure", ["raises", "nan"])
@pytest.mark.parametrize("kernel", ["numpy", "compiled"])
def test_an_update_that_fails_in_its_last_step_changes_nothing(kernel, failure):
    """The horizon's basis rows, which only the last step reads, are given a column too many (the step raises)
    or a NaN (the outputs are not finite): every other step has run (RLS, confidence sums, fit), and the predictor
    keeps the state from before the call, bit for bit, and goes on as a twin that never saw it."""
    subject = make_predictor("library", LIBRARY, kernel=kernel)
    twin = make_predictor("library", LIBRARY, kernel=kernel)
    model = subject._model_fields                    # the model the predictor passes its kernel
    horizon_field = LibraryModel._fields.index("horizon_basis")
    horizon_basis = model[horizon_field]
    if failure == "raises":
        poisoned = np.hstack([horizon_basis, horizon_basis[:, :1]])
    else:
        poisoned = horizon_basis.copy()
        poisoned[0, 0] = np.nan
    failing = model[:horizon_field] + (poisoned,) + model[horizon_field + 1:]
    for k, phase in enumerate(np.linspace(0.0, 1.0, 30)):
        y = movement_value(phase, 2)
        if k % 7 == 3:
            subject._model_fields = failing
            with pytest.raises(ValueError if failure == "raises" else FloatingPointError):
                subject.update(phase, y)
            subject._model_fields = model
            assert_same_predictor(subject, twin, f"sample {k}")
        assert_identical(subject.update(phase, y), twin.update(phase, y), f"sample {k}")


def test_a_baseline_update_that_fails_changes_nothing(monkeypatch):
    subject = make_predictor("baseline", LIBRARY)
    twin = make_predictor("baseline", LIBRARY)
    cholesky = np.linalg.cholesky

    def fail(matrix):
        raise np.linalg.LinAlgError("injected")

    for k, phase in enumerate(np.linspace(0.0, 1.0, 150)):          # past the first growth of its buffers (64)
        y = movement_value(phase, 2)
        if k % 9 == 4:
            monkeypatch.setattr(np.linalg, "cholesky", fail)
            with pytest.raises(np.linalg.LinAlgError):
                subject.update(phase, y)
            monkeypatch.setattr(np.linalg, "cholesky", cholesky)
            assert_same_predictor(subject, twin, f"sample {k}")
        assert_identical(subject.update(phase, y), twin.update(phase, y), f"sample {k}")


def non_psd_library():
    """A library whose covariances are negative definite (the loader refuses such files; the core must not break)."""
    basis = RBFBasis(8)
    rng = np.random.default_rng(0)
    primitives = [ProMP(name, rng.normal(size=(2, 8)), -np.eye(16), ("a", "b"), 1.0, 3) for name in ("p", "q")]
    return ProMPLibrary(primitives, basis)


def test_the_baseline_refuses_a_library_with_negative_covariances():
    with pytest.raises(ValueError, match="primitive 'p': the weight covariance has no positive eigenvalue"):
        make_predictor("baseline", non_psd_library())


@pytest.mark.parametrize("kernel", ["numpy", "compiled"])
def test_a_library_with_negative_covariances_fails_the_update_and_changes_nothing(kernel):
    predictor = make_predictor("library", non_psd_library(), kernel=kernel)
    fresh = LibraryArrays(predictor.library).new_state()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)            # the numpy kernel's NaN on the way
        with pytest.raises((np.linalg.LinAlgError, FloatingPointError)):
            predictor.update(0.5, [0.0, 0.0])
    assert (predictor.last_phase, predictor.n_observations) == (None, 0)
    for field, array in predictor.state._asdict().items():
        np.testing.assert_array_equal(array, getattr(fresh, field), err_msg=field)


@pytest.mark.parametrize("kernel", ["numpy", "compiled"])
def test_update_from_fields_changes_the_state_only_when_every_output_is_finite(kernel):
    library_kernel = KERNELS[Kernel(kernel)]
    params = validate_parameters(Method.LIBRARY, {})
    arrays = LibraryArrays(LIBRARY)
    model = arrays.model(params, LIBRARY.basis(np.linspace(0.0, 1.0, 20)),
                         (params["observation_noise"] * arrays.data_scale) ** 2)
    state = arrays.new_state()
    arguments = (tuple(model), tuple(arrays.settings(params)), tuple(state), tuple(arrays.new_output(20)))
    each = np.ones(len(LIBRARY))                            # every primitive at the same phase
    assert library_kernel.update_from_fields(*arguments, 0.4 * each, 0.01 * each, 0 * each, np.array([0.2, -0.1]))
    assert state.target_weights.any()                       # a successful update changed the state
    state.fit_information[0, 0, 0, 0] = np.nan              # a state that can only give NaN
    before = LibraryState(*(array.copy() for array in state))
    with np.errstate(all="ignore"):
        try:                                                 # numpy: NaN all the way, compiled: Cholesky refuses it
            finite = library_kernel.update_from_fields(*arguments, 0.5 * each, 0.01 * each, 0 * each,
                                                       np.array([0.2, -0.1]))
        except np.linalg.LinAlgError:
            finite = kernel == "numpy"
    assert not finite
    for field, array in state._asdict().items():
        np.testing.assert_array_equal(array, getattr(before, field), err_msg=field)


def test_baseline_survives_a_nearly_singular_library():
    """Sigma_w of rank 3 plus 1e-15 I (condition number 3e14): its plain inverse is not positive definite, the
    Cholesky factorization of Eq. 2 failed on the first sample; the eigenvalue floor makes it well posed."""
    rng = np.random.default_rng(1)
    primitives = []
    for name in ("p", "q"):
        root = rng.normal(size=(24, 3))
        primitives.append(ProMP(name, rng.normal(size=(2, 12)), root @ root.T * 0.01 + 1e-15 * np.eye(24),
                                ("a", "b"), 1.0, 5))
    library = ProMPLibrary(primitives, RBFBasis(12))
    for method, kernel in RUNS:
        predictor = predictor_for(method, kernel, library)
        for phase in np.linspace(0.0, 1.0, 60):
            prediction = predictor.update(phase, movement_value(phase, 2))
        assert_sane(prediction, f"{method} {kernel}")
