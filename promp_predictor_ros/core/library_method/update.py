"""One update of the library method: the steps of Eqs. 5-15 in order, once for every kernel.

:func:`library_update` is written once. Each kernel's version is that same
code with the kernel's steps bound to the step names (:func:`bound_to`), so
the numba twin of the whole update calls the numba twins of the steps.
"""

from __future__ import annotations

import types

import numpy as np

from .approach import approach_coefficients
from .basis_row import basis_row
from .conditioning import align_in_time, blend_and_condition
from .contributions import primitive_contributions
from .fit import fit_scale_shift
from .horizon import horizon
from .model import LibraryModel, LibraryOutput, LibrarySettings, LibraryState
from .rls import rls_update

#: The steps of an update, in order: every kernel provides each under this name.
STEP_NAMES = ("basis_row", "rls_update", "approach_coefficients", "fit_scale_shift", "primitive_contributions",
              "align_in_time", "blend_and_condition", "horizon")


def library_update(model, settings, state, output, phases, steps, time_prior, y):
    """Update ``state`` with the sample ``y`` (D,) at each primitive's phase ``phases`` (N,), ``steps`` (N,)
    after its last, with the log prior density of each primitive's time scaling ``time_prior`` (N,); write
    ``output``."""
    n_prims, n_dofs, n_basis = state.target_weights.shape
    psi = np.empty((n_prims, n_basis))
    approach = np.empty((n_prims, n_basis))
    target_values = np.empty((n_prims, n_dofs, n_basis))
    blend_psi = np.empty(n_basis)
    blend_values = np.empty((n_dofs, n_basis))
    aligned_means = np.empty((n_prims, n_dofs, n_basis))
    basis_row(model, settings, phases, psi)
    rls_update(model, settings, state, psi, steps, y)                                      # Eq. 5
    approach_coefficients(model, settings, state, psi, phases, approach)                   # Eqs. 6-7
    fit_scale_shift(model, settings, state, psi, approach, steps, y, output.scale, output.shift)     # Eq. 8
    primitive_contributions(model, settings, state, phases, time_prior, output.scale, output.shift,      # Eqs. 9-12
                            target_values, output.contributions)
    align_in_time(model, settings, state, phases, psi, target_values, output.contributions, output.phase,
                  blend_psi, blend_values, aligned_means)
    blend_and_condition(model, settings, output.phase[0], blend_psi, y, blend_values,             # Eqs. 13-15
                        output.contributions, output.scale, output.shift, aligned_means, output.weight_mean,
                        output.weight_covariance)
    horizon(model, output.weight_mean, output.weight_covariance, output.horizon_mean, output.horizon_variance)


def update_from_fields(model, settings, state, output, phases, steps, time_prior, y):
    """:func:`library_update` on the records given as plain tuples; ``state`` changes only if it succeeds.

    The update runs on a copy of the state, written back only when every output
    is finite: if a step raises, or an output is not finite (the return value is
    then False), ``state`` is as it was. numba checks the types of a plain tuple
    of arrays at the call several times faster than those of a named tuple, so
    the predictor calls this.
    """
    state, output = LibraryState(*state), LibraryOutput(*output)
    working = LibraryState(state.rls_covariance.copy(), state.target_weights.copy(), state.confidence_sum.copy(),
                           state.fit_information.copy(), state.fit_vector.copy())
    library_update(LibraryModel(*model), LibrarySettings(*settings), working, output, phases, steps, time_prior, y)
    # Every other output and every state array feeds the horizon, and NaN and Inf propagate through its sums
    # (as they do through these two: the predictions are far below the 1e308 at which a finite sum overflows).
    if not np.isfinite(output.horizon_mean.sum() + output.horizon_variance.sum()):
        return False
    state.rls_covariance[...] = working.rls_covariance
    state.target_weights[...] = working.target_weights
    state.confidence_sum[...] = working.confidence_sum
    state.fit_information[...] = working.fit_information
    state.fit_vector[...] = working.fit_vector
    return True


def bound_to(function, name, **functions):
    """``function``'s code under ``name``, its global names in ``functions`` bound to those instead."""
    bound = types.FunctionType(function.__code__, {**function.__globals__, **functions}, name,
                               function.__defaults__, function.__closure__)
    bound.__qualname__ = name
    bound.__doc__ = function.__doc__
    return bound
