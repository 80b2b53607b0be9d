"""Eqs. 6-7: confidence in the target weights, and the approach coefficients that decay away from t_k."""

from __future__ import annotations

import numpy as np

from .twins import compiled_twin


def approach_coefficients(model, settings, state, psi, phase, approach):
    """Add ``psi`` to ``state.confidence_sum`` and write b_m (M,) into ``approach``."""
    confidence_sum = state.confidence_sum
    confidence_sum += psi
    # Eq. 6: a_m = sum_k Psi_m(t_k) / sum_j sum_k Psi_j(t_k)
    confidence = confidence_sum / confidence_sum.sum()
    # Eq. 7: b_m = a_m exp(-r |t_k - c_m|)
    approach[:] = confidence * np.exp(-settings.approach_decay * np.abs(phase - model.centers))


@compiled_twin
def approach_coefficients_compiled(model, settings, state, psi, phase, approach):
    """Add ``psi`` to ``state.confidence_sum`` and write b_m (M,) into ``approach``."""
    confidence_sum = state.confidence_sum
    confidence_sum += psi
    # Eqs. 6-7: b_m = a_m exp(-r |t_k - c_m|), a_m = sum_k Psi_m(t_k) / sum_j sum_k Psi_j(t_k)
    approach[:] = (confidence_sum / confidence_sum.sum()
                   * np.exp(-settings.approach_decay * np.abs(phase - model.centers)))
