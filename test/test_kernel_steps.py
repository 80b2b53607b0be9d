"""Each step of the library method: its numpy code against its numba twin, on random inputs.

A mismatch names the step (and so the equation) and the array it wrote differently.
"""

import inspect

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_kernels import make_library

from promp_predictor_ros.core.library_method import KERNELS, Kernel, LibraryArrays, LibraryState
from promp_predictor_ros.core.library_method.conditioning import MIN_NOISE_RATIO, blend
from promp_predictor_ros.core.library_method.update import STEP_NAMES
from promp_predictor_ros.core.parameters import Method, validate_parameters

pytestmark = pytest.mark.skipif(Kernel.COMPILED not in KERNELS, reason="numba does not import")


def random_spd(rng, *shape):
    """Random symmetric positive definite matrices of shape (..., K, K)."""
    factor = rng.normal(size=shape + (shape[-1],))
    return factor @ np.swapaxes(factor, -1, -2) + shape[-1] * np.eye(shape[-1])


def random_arguments(rng, n_dofs, n_primitives, n_basis, horizon, params):
    """Every argument any step takes, by name, with shapes that fit together."""
    library = make_library(n_dofs, n_primitives, n_basis, seed=int(rng.integers(2**16)))
    arrays = LibraryArrays(library)
    basis = library.basis
    horizon_basis = basis(np.linspace(0.0, 1.0, horizon))
    observation_variance = (params["observation_noise"] * arrays.data_scale) ** 2
    # every primitive at its own phase, or (the known-phase mode) all at one
    phases = rng.uniform(0.0, 1.2, n_primitives) if rng.uniform() < 0.7 else np.full(n_primitives, rng.uniform(0, 1.2))
    fit_information = random_spd(rng, n_primitives, n_dofs, 2)
    contributions = rng.uniform(0.01, 1.0, n_primitives)
    return dict(
        model=arrays.model(params, horizon_basis, observation_variance),
        settings=arrays.settings(params),
        state=LibraryState(rls_covariance=random_spd(rng, n_primitives, n_basis) * rng.uniform(0.01, 10.0),
                           target_weights=rng.normal(size=(n_primitives, n_dofs, n_basis)),
                           confidence_sum=rng.uniform(0.0, 5.0, (n_primitives, n_basis)) + basis(phases),
                           fit_information=fit_information,
                           fit_vector=rng.normal(size=(n_primitives, n_dofs, 2))),
        phases=phases,
        steps=rng.uniform(0.0, 0.05, n_primitives),
        time_prior=rng.normal(0.0, 3.0, n_primitives),
        phase=rng.uniform(0.0, 1.2),
        blend_phase=np.full(1, np.nan),
        y=rng.normal(size=n_dofs),
        psi=basis(phases),
        blend_psi=basis(phases[:1])[0],
        approach=rng.uniform(0.0, 1.0, (n_primitives, n_basis)),
        scale=rng.uniform(0.3, 2.0, (n_primitives, n_dofs)),
        shift=rng.normal(0.0, 0.5, (n_primitives, n_dofs)),
        target_values=rng.normal(size=(n_primitives, n_dofs, n_basis)),
        blend_values=rng.normal(size=(n_dofs, n_basis)),
        aligned_means=rng.normal(size=(n_primitives, n_dofs, n_basis)),
        contributions=contributions / contributions.sum(),
        weight_mean=rng.normal(size=(n_dofs, n_basis)),
        weight_covariance=random_spd(rng, n_dofs, n_basis) * 0.1,
        horizon_mean=np.full((horizon, n_dofs), np.nan),
        horizon_variance=np.full((horizon, n_dofs), np.nan),
    )


def copied(value):
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, LibraryState):
        return LibraryState(*(array.copy() for array in value))
    return value


def arrays_of(arguments):
    """Every array an argument holds, by a name that says where it is."""
    for name, value in arguments.items():
        if isinstance(value, np.ndarray):
            yield name, value
        elif isinstance(value, LibraryState):
            yield from ((f"state.{field}", array) for field, array in value._asdict().items())


def test_every_step_has_one_signature_in_both_kernels():
    numpy_kernel, compiled_kernel = KERNELS[Kernel.NUMPY], KERNELS[Kernel.COMPILED]
    for name in STEP_NAMES + ("library_update",):
        numpy_step, compiled_step = getattr(numpy_kernel, name), getattr(compiled_kernel, name)
        assert inspect.signature(compiled_step.py_func) == inspect.signature(numpy_step), name


@settings(max_examples=70, deadline=None)
@given(step_name=st.sampled_from(STEP_NAMES), n_dofs=st.integers(1, 4), n_primitives=st.integers(1, 4),
       n_basis=st.integers(2, 16), horizon=st.integers(2, 40), seed=st.integers(0, 2**16),
       forgetting_factor=st.floats(0.5, 1.0), fit_forgetting_factor=st.floats(0.5, 1.0),
       approach_decay=st.floats(0.0, 200.0), noise_growth=st.floats(0.0, 100.0),
       scale_prior_std=st.floats(0.01, 10.0), shift_prior_std=st.floats(0.01, 10.0),
       fit_scale_prior_range_floor=st.sampled_from([0.0, 0.3, 1.0]))
def test_each_step_agrees_with_its_compiled_twin(step_name, n_dofs, n_primitives, n_basis, horizon, seed,
                                                 **params):
    rng = np.random.default_rng(seed)
    params = validate_parameters(Method.LIBRARY, params)
    arguments = random_arguments(rng, n_dofs, n_primitives, n_basis, horizon, params)
    assert_twins_agree(step_name, arguments)


def assert_twins_agree(step_name, arguments, rtol=1e-7, atol=None):
    """Run the step's numpy code and its twin on copies of ``arguments``: both write the same finite arrays.

    ``atol`` maps an array's name to its absolute tolerance (default 1e-9 times its largest value, or 1e-9).
    Returns what the numpy code wrote, by name.
    """
    written = {}
    for kernel in (Kernel.NUMPY, Kernel.COMPILED):
        step = getattr(KERNELS[kernel], step_name)
        names = inspect.signature(step if kernel == Kernel.NUMPY else step.py_func).parameters
        own = {name: copied(arguments[name]) for name in names}
        step(**own) if kernel == Kernel.NUMPY else step(*own.values())
        written[kernel] = dict(arrays_of(own))
    for name, expected in written[Kernel.NUMPY].items():
        actual = written[Kernel.COMPILED][name]
        assert np.isfinite(expected).all(), f"{step_name}: {name} is not finite"
        tolerance = (atol or {}).get(name, 1e-9 * max(1.0, np.abs(expected).max()))
        np.testing.assert_allclose(actual, expected, rtol=rtol, atol=tolerance,
                                   err_msg=f"{step_name} wrote {name} differently")
    return written[Kernel.NUMPY]


@settings(max_examples=40, deadline=None)
@given(n_dofs=st.integers(1, 4), n_primitives=st.integers(1, 4), n_basis=st.integers(2, 16),
       seed=st.integers(0, 2**16), approach_decay=st.floats(80.0, 1000.0))
def test_eq12_far_past_the_last_center_where_every_approach_coefficient_underflows(n_dofs, n_primitives, n_basis,
                                                                                  seed, approach_decay):
    """Issue 11, finding 2: b_m = a_m e^{-r |t_k - c_m|} is 0 at every center for r (t_k - 1) > 745 (t_k > 10.31 at
    the default r = 80), and d_n was 0 / 0; the weights relative to the nearest center give finite d_n."""
    rng = np.random.default_rng(seed)
    params = validate_parameters(Method.LIBRARY, dict(approach_decay=approach_decay))
    arguments = random_arguments(rng, n_dofs, n_primitives, n_basis, 5, params)
    arguments["phases"] = rng.uniform(1.0 + 746.0 / approach_decay, 11.0 + 746.0 / approach_decay, n_primitives)
    assert not np.exp(-approach_decay * np.abs(arguments["phases"][:, None] - arguments["model"].centers)).any()
    written = assert_twins_agree("primitive_contributions", arguments)
    assert written["contributions"].sum() == pytest.approx(1.0)


@settings(max_examples=40, deadline=None)
@given(n_dofs=st.integers(1, 4), n_primitives=st.integers(1, 4), n_basis=st.integers(2, 16),
       seed=st.integers(0, 2**16), collinear=st.booleans(), magnitude=st.sampled_from([0.0, 1e-300, 1.0, 1e6]))
def test_eq8_with_singular_information_falls_back_to_the_prior_in_both_twins(n_dofs, n_primitives, n_basis, seed,
                                                                            collinear, magnitude):
    """R of the fit worn to 0 (or to denormals) by forgetting, or of collinear rows (a constant primitive):
    Cramer's rule would give 0 / 0 or a scale of 1e16; both twins add the prior back (fit.py)."""
    rng = np.random.default_rng(seed)
    arguments = random_arguments(rng, n_dofs, n_primitives, n_basis, 5, validate_parameters(Method.LIBRARY, {}))
    value = rng.uniform(-2.0, 2.0, (n_primitives, n_dofs))
    rows = np.stack([value, np.ones_like(value)], axis=-1) if collinear else np.zeros((n_primitives, n_dofs, 2))
    arguments["state"].fit_information[:] = magnitude * rows[..., :, None] * rows[..., None, :]
    arguments["state"].fit_vector[:] = magnitude * rows[..., 0:1] * rows * rng.uniform(0.5, 2.0)
    arguments["steps"][:] = 0.0                                # no new rows: R stays singular
    written = assert_twins_agree("fit_scale_shift", arguments)
    if not collinear or magnitude == 0.0:                      # nothing informs (u, v): the prior (1, 0)
        np.testing.assert_allclose(written["scale"], 1.0)
        np.testing.assert_allclose(written["shift"], 0.0, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(n_dofs=st.integers(1, 4), n_primitives=st.integers(1, 4), n_basis=st.integers(2, 16),
       seed=st.integers(0, 2**16), fit_forgetting_factor=st.floats(0.5, 1.0),
       fit_prior_weight=st.one_of(st.just(0.0), st.floats(1e-4, 1e3)), fit_scale_prior_std=st.floats(1e-3, 1e3),
       fit_shift_prior_std=st.floats(1e-3, 1e3), scale_penalty=st.floats(1e-6, 10.0),
       fit_prior_dof=st.sampled_from([0.3, 1.0, 10.0, 1e6]),
       fit_prior_linear_beyond=st.sampled_from([0.01, 0.3, 1.0, 10.0, 1e6]),
       fit_scale_prior_range_floor=st.sampled_from([0.0, 0.2, 1.0]),
       magnitude=st.sampled_from([0.0, 1e-3, 1.0, 1e3]))
def test_eq8_prior_not_forgotten_agrees_in_both_twins(n_dofs, n_primitives, n_basis, seed, magnitude, **params):
    """The prior on log u and on v added at the solve (reweighted solves from two starts), on data rows
    R, q from nothing (a movement's first sample) to large, Student-t to Gaussian, its cost linear beyond
    0.01 to 1e6 standard deviations (pseudo-Huber to quadratic), the scale prior narrowed on DoFs of a small
    range or not, and with the prior off."""
    rng = np.random.default_rng(seed)
    arguments = random_arguments(rng, n_dofs, n_primitives, n_basis, 5, validate_parameters(Method.LIBRARY, params))
    arguments["state"].fit_information[:] *= magnitude
    arguments["state"].fit_vector[:] *= magnitude
    written = assert_twins_agree("fit_scale_shift", arguments)
    assert np.isfinite(written["scale"]).all() and np.isfinite(written["shift"]).all()


@settings(max_examples=40, deadline=None)
@given(n_dofs=st.integers(1, 4), n_primitives=st.integers(1, 4), n_basis=st.integers(2, 16),
       seed=st.integers(0, 2**16), scale=st.sampled_from([1e6, 1e9, 1e12]))
def test_eq15_with_a_blend_far_wider_than_the_noise_both_twins_bound_the_jitter(n_dofs, n_primitives, n_basis, seed,
                                                                               scale):
    """Scales u_n of 1e6..1e12 (a fit pulled by samples far outside the library) with the least noise: the
    noise is raised to MIN_NOISE_RATIO times the prior variance, and the posterior blocks are PSD.

    The posterior is the prior corrected by what the via-points explain, and the bound leaves the innovation
    a condition number of up to K / MIN_NOISE_RATIO: the twins' rounding differs by up to that times eps of
    the prior's size (not of the posterior's): K eps / MIN_NOISE_RATIO of it for K via-points (at most M + 1),
    3e-5 at M = 13, which the test allows (it saw 1.5e-6 over 430 draws of D = 1, N = 2, M = 13 at 1e6).
    """
    rng = np.random.default_rng(seed)
    params = validate_parameters(Method.LIBRARY, dict(observation_noise=1e-4, noise_base=1e-4))
    arguments = random_arguments(rng, n_dofs, n_primitives, n_basis, 5, params)
    arguments["scale"] = arguments["scale"] * scale
    model = arguments["model"]
    arguments["aligned_means"] = model.means.copy()              # the library's own (smooth) means
    blend_mean, blend_covariance = blend(arguments["contributions"], arguments["scale"], arguments["shift"],
                                         arguments["aligned_means"], model.blocks)
    prior_variance = np.einsum("m,dmk,k->d", arguments["blend_psi"], blend_covariance, arguments["blend_psi"])
    assert (MIN_NOISE_RATIO * prior_variance > model.observation_variance).all()     # the bound acts at y
    jitter = (n_basis + 1) * np.finfo(float).eps / MIN_NOISE_RATIO
    written = assert_twins_agree("blend_and_condition", arguments,
                                 atol={"weight_mean": jitter * np.abs(blend_mean).max(),
                                       "weight_covariance": jitter * np.abs(blend_covariance).max()})
    blocks = written["weight_covariance"]
    assert (np.linalg.eigvalsh(blocks).min(axis=1) >= -1e-9 * np.abs(blocks).max(axis=(1, 2))).all()


def test_step_arguments_are_the_ones_the_steps_take():
    """The generator above covers every argument of every step (a new argument must get a random value)."""
    arguments = random_arguments(np.random.default_rng(0), 2, 2, 5, 7, validate_parameters(Method.LIBRARY, {}))
    for name in STEP_NAMES:
        assert set(inspect.signature(getattr(KERNELS[Kernel.NUMPY], name)).parameters) <= set(arguments), name


@settings(max_examples=30, deadline=None)
@given(n_dofs=st.integers(1, 4), n_primitives=st.integers(1, 4), n_basis=st.integers(3, 16),
       seed=st.integers(0, 2**16), uniform=st.booleans())
def test_the_primitives_are_blended_in_time(n_dofs, n_primitives, n_basis, seed, uniform):
    """align_in_time: at one phase nothing moves (exactly); at their own phases z_n each primitive's mean on the
    blend's axis z = sum_n d_n z_n takes, at the blend's centers c, its own values at rho_n c (rho_n = z_n / z),
    and the target values there are the contributions' mixture of each w-hat_n at those times."""
    rng = np.random.default_rng(seed)
    arguments = random_arguments(rng, n_dofs, n_primitives, n_basis, 5, validate_parameters(Method.LIBRARY, {}))
    uniform = uniform or n_primitives == 1                     # one primitive: one phase
    phases = np.full(n_primitives, 0.4) if uniform else rng.uniform(0.2, 1.1, n_primitives)
    basis_rows = make_library(n_dofs, n_primitives, n_basis, seed=0).basis
    arguments.update(phases=phases, psi=basis_rows(phases))
    written = assert_twins_agree("align_in_time", arguments)
    model, state, contributions = arguments["model"], arguments["state"], arguments["contributions"]
    if uniform:
        assert written["blend_phase"][0] == 0.4
        np.testing.assert_array_equal(written["aligned_means"], model.means)
        np.testing.assert_array_equal(written["blend_values"], arguments["target_values"][0])
        np.testing.assert_array_equal(written["blend_psi"], arguments["psi"][0])
        return
    blend_phase = contributions @ phases
    assert written["blend_phase"][0] == pytest.approx(blend_phase)
    np.testing.assert_allclose(written["blend_psi"], basis_rows(blend_phase)[0], rtol=1e-12)
    own = np.stack([basis_rows(phase / blend_phase * model.centers) for phase in phases])    # Psi(rho_n c), (N, M, M)
    np.testing.assert_allclose(np.einsum("km,ndm->ndk", model.center_basis, written["aligned_means"]),
                               np.einsum("nkm,ndm->ndk", own, model.means), atol=1e-9)
    np.testing.assert_allclose(written["blend_values"],
                               np.einsum("n,nkm,ndm->dk", contributions, own, state.target_weights), atol=1e-9)


@pytest.mark.parametrize("n_basis", [2, 3, 25, 60])
def test_the_compiled_basis_row_by_neighbour_ratios_equals_the_normalized_gaussians(n_basis):
    """The compiled row (two exponentials and ratios of neighbours) against the direct formula, also far outside
    [0, 1] and half-way between centers, where the nearest center changes."""
    from promp_predictor_ros.core.basis import RBFBasis, normalized_gaussians
    from promp_predictor_ros.core.library_method.basis_row import normalized_row

    basis = RBFBasis(n_basis)
    spacing = 1.0 / (n_basis - 1)
    phases = np.concatenate([np.linspace(-0.5, 1.6, 301), (np.arange(n_basis) + 0.5) * spacing, [0.0, 1.0]])
    row = np.empty(n_basis)
    for phase in phases:
        normalized_row(basis.centers, basis.variance, phase, row)
        expected = normalized_gaussians(phase, basis.centers, basis.variance)[0]
        np.testing.assert_allclose(row, expected, rtol=1e-11, atol=1e-300, err_msg=f"phase {phase}")
        assert row.sum() == pytest.approx(1.0, abs=1e-14)
