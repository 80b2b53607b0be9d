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
from .conditioning import blend_and_condition
from .contributions import primitive_contributions
from .fit import fit_scale_shift
from .horizon import horizon
from .model import LibraryModel, LibraryOutput, LibrarySettings, LibraryState
from .rls import rls_update

#: The steps of an update, in order: every kernel provides each under this name.
STEP_NAMES = ("basis_row", "rls_update", "approach_coefficients", "fit_scale_shift", "primitive_contributions",
              "blend_and_condition", "horizon")


def library_update(model, settings, state, output, phase, step, y):
    """Update ``state`` with the sample ``y`` (D,) at ``phase``, ``step`` after the last; write ``output``."""
    n_dofs, n_basis = state.target_weights.shape
    psi = np.empty(n_basis)
    approach = np.empty(n_basis)
    target_values = np.empty((n_dofs, n_basis))
    basis_row(model, settings, phase, psi)
    rls_update(model, settings, state, psi, step, y)                                       # Eq. 5
    approach_coefficients(model, settings, state, psi, phase, approach)                    # Eqs. 6-7
    fit_scale_shift(model, settings, state, psi, approach, step, y, output.scale, output.shift)      # Eq. 8
    primitive_contributions(model, settings, state, phase, output.scale, output.shift, target_values,  # Eqs. 9-12
                            output.contributions)
    blend_and_condition(model, settings, phase, psi, y, target_values, output.contributions,      # Eqs. 13-15
                        output.scale, output.shift, output.weight_mean, output.weight_covariance)
    horizon(model, output.weight_mean, output.weight_covariance, output.horizon_mean, output.horizon_variance)


def update_from_fields(model, settings, state, next_state, output, phase, step, y):
    """:func:`library_update` of a copy of ``state`` written into ``next_state``, on the records as tuples.

    ``state`` is only read, so a caller whose update fails (raises, or returns
    False: an output is not finite) still has the state from before it. numba
    checks the types of a plain tuple of arrays at the call several times
    faster than those of a named tuple, so the predictor calls this.
    """
    state, next_state, output = LibraryState(*state), LibraryState(*next_state), LibraryOutput(*output)
    next_state.rls_covariance[...] = state.rls_covariance
    next_state.target_weights[...] = state.target_weights
    next_state.confidence_sum[...] = state.confidence_sum
    next_state.fit_information[...] = state.fit_information
    next_state.fit_vector[...] = state.fit_vector
    library_update(LibraryModel(*model), LibrarySettings(*settings), next_state, output, phase, step, y)
    return (np.isfinite(output.horizon_mean).all() and np.isfinite(output.horizon_variance).all()
            and np.isfinite(output.weight_mean).all() and np.isfinite(output.weight_covariance).all()
            and np.isfinite(output.contributions).all() and np.isfinite(output.scale).all()
            and np.isfinite(output.shift).all())


def bound_to(function, name, **functions):
    """``function``'s code under ``name``, its global names in ``functions`` bound to those instead."""
    bound = types.FunctionType(function.__code__, {**function.__globals__, **functions}, name,
                               function.__defaults__, function.__closure__)
    bound.__qualname__ = name
    bound.__doc__ = function.__doc__
    return bound
