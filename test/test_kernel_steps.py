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
    phase = rng.uniform(0.0, 1.2)
    fit_information = random_spd(rng, n_primitives, n_dofs, 2)
    contributions = rng.uniform(0.01, 1.0, n_primitives)
    return dict(
        model=arrays.model(params, horizon_basis, observation_variance),
        settings=arrays.settings(params),
        state=LibraryState(rls_covariance=random_spd(rng, n_basis) * rng.uniform(0.01, 10.0),
                           target_weights=rng.normal(size=(n_dofs, n_basis)),
                           confidence_sum=rng.uniform(0.0, 5.0, n_basis) + basis(phase)[0],
                           fit_information=fit_information,
                           fit_vector=rng.normal(size=(n_primitives, n_dofs, 2))),
        phase=phase,
        step=rng.uniform(0.0, 0.05),
        y=rng.normal(size=n_dofs),
        psi=basis(phase)[0],
        approach=rng.uniform(0.0, 1.0, n_basis),
        scale=rng.uniform(0.3, 2.0, (n_primitives, n_dofs)),
        shift=rng.normal(0.0, 0.5, (n_primitives, n_dofs)),
        target_values=rng.normal(size=(n_dofs, n_basis)),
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
       scale_prior_std=st.floats(0.01, 10.0), shift_prior_std=st.floats(0.01, 10.0))
def test_each_step_agrees_with_its_compiled_twin(step_name, n_dofs, n_primitives, n_basis, horizon, seed,
                                                 **params):
    rng = np.random.default_rng(seed)
    params = validate_parameters(Method.LIBRARY, params)
    arguments = random_arguments(rng, n_dofs, n_primitives, n_basis, horizon, params)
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
        np.testing.assert_allclose(actual, expected, rtol=1e-7, atol=1e-9 * max(1.0, np.abs(expected).max()),
                                   err_msg=f"{step_name} wrote {name} differently")


def test_step_arguments_are_the_ones_the_steps_take():
    """The generator above covers every argument of every step (a new argument must get a random value)."""
    arguments = random_arguments(np.random.default_rng(0), 2, 2, 5, 7, validate_parameters(Method.LIBRARY, {}))
    for name in STEP_NAMES:
        assert set(inspect.signature(getattr(KERNELS[Kernel.NUMPY], name)).parameters) <= set(arguments), name
