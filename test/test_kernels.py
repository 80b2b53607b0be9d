"""The compiled kernel of the library method against its numpy code, and how a kernel is chosen."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from promp_predictor_ros.core import ProMPLibrary, make_predictor
from promp_predictor_ros.core.predictors import KERNEL_VARIABLE, resolve_kernel

FIELDS = ("mean", "variance", "contributions", "scale", "shift", "weight_mean", "weight_covariance")


def make_library(n_dofs, n_primitives, n_basis, seed):
    rng = np.random.default_rng(seed)
    phase = np.linspace(0.0, 1.0, 80)
    demos = {f"p{n}": [np.stack([rng.uniform(0.5, 2.0) * np.sin(rng.uniform(1, 7) * phase + d)
                                 + rng.normal(0, 0.05, phase.size) for d in range(n_dofs)], axis=1)
                       for _ in range(4)]
             for n in range(n_primitives)}
    return ProMPLibrary.train(demos, n_basis=n_basis)


def assert_same_predictions(numpy_prediction, compiled_prediction, where):
    """Equal up to rounding: the kernels solve Eq. 15 differently (triangular inverse and products vs
    forward substitution), so they differ by up to cond(S) * eps, and the innovation S is ill-conditioned
    when there are fewer basis functions than via-points (M = 2: every row is [a, 1 - a])."""
    for field in FIELDS:
        expected = getattr(numpy_prediction, field)
        np.testing.assert_allclose(getattr(compiled_prediction, field), expected, rtol=1e-6,
                                   atol=1e-9 * max(1.0, np.abs(expected).max()), err_msg=f"{field} at {where}")


@settings(max_examples=40, deadline=None)
@given(n_dofs=st.integers(1, 4), n_primitives=st.integers(1, 4), n_basis=st.integers(2, 20),
       seed=st.integers(0, 2**16), n_samples=st.integers(1, 150), horizon=st.integers(2, 60),
       forgetting_factor=st.floats(0.5, 1.0), noise_growth=st.floats(0.0, 100.0),
       continuity_weight=st.floats(0.0, 10.0), offset=st.floats(-3.0, 3.0))
def test_compiled_kernel_gives_the_numpy_predictions(n_dofs, n_primitives, n_basis, seed, n_samples, horizon,
                                                     forgetting_factor, noise_growth, continuity_weight, offset):
    library = make_library(n_dofs, n_primitives, n_basis, seed)
    # The offset takes samples many library ranges away (with M = 2 a mean trajectory hardly moves).
    params = dict(horizon=horizon, forgetting_factor=forgetting_factor, noise_growth=noise_growth,
                  continuity_weight=continuity_weight, max_deviation=1e9)
    reference = make_predictor("library", library, kernel="numpy", **params)
    compiled = make_predictor("library", library, kernel="compiled", **params)
    assert (reference.kernel, compiled.kernel) == ("numpy", "compiled")
    rng = np.random.default_rng(seed)
    phases = np.sort(rng.uniform(0.0, 1.1, n_samples))         # also past the end of the movement
    values = np.sin(3.0 * phases[:, None] + np.arange(n_dofs)) + offset
    for k, (phase, y) in enumerate(zip(phases, values)):
        assert_same_predictions(reference.update(phase, y), compiled.update(phase, y), f"sample {k}")
    np.testing.assert_allclose(compiled.target_weights, reference.target_weights, rtol=1e-6,
                               atol=1e-9 * max(1.0, np.abs(reference.target_weights).max()))


def test_kernels_agree_through_configure_and_reset():
    library = make_library(3, 3, 15, seed=5)
    predictors = [make_predictor("library", library, kernel=kernel) for kernel in ("numpy", "compiled")]
    phases = np.linspace(0.0, 1.0, 90)
    for k, phase in enumerate(phases):
        if k == 30:
            for predictor in predictors:
                predictor.configure(horizon=17, noise_base=0.3, scale_prior_std=1e3, shift_prior_std=1e3)
        if k == 60:
            for predictor in predictors:
                predictor.reset()
        y = np.cos(2.0 * phase + np.arange(3)) * 1.5
        numpy_prediction, compiled_prediction = (predictor.update(phase, y) for predictor in predictors)
        assert compiled_prediction.mean.shape == ((17 if k >= 30 else 100), 3)
        assert_same_predictions(numpy_prediction, compiled_prediction, f"sample {k}")


def test_compiled_kernel_rejects_bad_input_like_the_numpy_one():
    predictor = make_predictor("library", make_library(2, 2, 10, seed=1), kernel="compiled")
    predictor.update(0.2, [0.0, 1.0])
    with pytest.raises(ValueError, match="phase went backwards"):
        predictor.update(0.1, [0.0, 1.0])
    with pytest.raises(ValueError, match="NaN or Inf"):
        predictor.update(0.3, [np.nan, 1.0])
    assert predictor.n_observations == 1                         # the bad samples left no trace


def test_kernel_is_chosen_by_argument_then_environment(monkeypatch):
    monkeypatch.setenv(KERNEL_VARIABLE, "numpy")
    library = make_library(1, 2, 8, seed=2)
    assert make_predictor("library", library).kernel == "numpy"
    assert make_predictor("library", library, kernel="compiled").kernel == "compiled"
    monkeypatch.setenv(KERNEL_VARIABLE, "auto")
    assert resolve_kernel() == "compiled"
    monkeypatch.setenv(KERNEL_VARIABLE, "fortran")
    with pytest.raises(ValueError, match=r"PROMP_PREDICTOR_KERNEL must be one of auto, compiled, numpy, "
                                         r"got 'fortran'"):
        make_predictor("library", library)
    with pytest.raises(ValueError, match=r"kernel must be one of auto, compiled, numpy, got 'gpu'"):
        make_predictor("library", library, kernel="gpu")


def test_without_numba_auto_falls_back_to_numpy_and_compiled_says_why():
    script = textwrap.dedent("""
        import sys
        sys.modules["numba"] = None                      # import numba now raises ImportError
        import numpy as np
        from promp_predictor_ros.core import ProMPLibrary, make_predictor
        from promp_predictor_ros.core.library_method import KERNELS
        phase = np.linspace(0.0, 1.0, 50)
        library = ProMPLibrary.train({"a": [np.sin(3 * phase)[:, None] + s for s in (0.0, 0.1, 0.2)]}, n_basis=8)
        print(*KERNELS, make_predictor("library", library, kernel="auto").kernel)
        try:
            make_predictor("library", library, kernel="compiled")
        except ValueError as error:
            print(error)
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                            env={**os.environ, "PROMP_PREDICTOR_KERNEL": "auto"})
    assert result.returncode == 0, result.stderr
    kernels, error = result.stdout.splitlines()
    assert kernels == "numpy numpy"
    assert error.startswith("kernel=compiled needs numba, which does not import: ")
