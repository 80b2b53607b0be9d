"""Eqs. 6-7: confidence in the target weights, and the approach coefficients that decay away from t_k.

Per primitive, on its own time axis (its phase z_n of the sample).
"""

from __future__ import annotations

import numpy as np

from .twins import compiled_twin


def approach_coefficients(model, settings, state, psi, phases, approach):
    """Add ``psi`` (N, M) to ``state.confidence_sum`` (N, M) and write b_m per primitive (N, M) into ``approach``."""
    confidence_sum = state.confidence_sum
    confidence_sum += psi
    # Eq. 6: a_m = sum_k Psi_m(t_k) / sum_j sum_k Psi_j(t_k)
    confidence = confidence_sum / confidence_sum.sum(axis=1, keepdims=True)
    # Eq. 7: b_m = a_m exp(-r |t_k - c_m|)
    approach[:] = confidence * np.exp(-settings.approach_decay * np.abs(phases[:, None] - model.centers))


@compiled_twin
def approach_coefficients_compiled(model, settings, state, psi, phases, approach):
    """Add ``psi`` (N, M) to ``state.confidence_sum`` (N, M) and write b_m per primitive (N, M) into ``approach``."""
    for n in range(phases.size):
        confidence_sum = state.confidence_sum[n]
        confidence_sum += psi[n]
        # Eqs. 6-7: b_m = a_m exp(-r |t_k - c_m|), a_m = sum_k Psi_m(t_k) / sum_j sum_k Psi_j(t_k)
        approach[n] = (confidence_sum / confidence_sum.sum()
                       * np.exp(-settings.approach_decay * np.abs(phases[n] - model.centers)))
