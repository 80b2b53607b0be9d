"""Eq. 5: recursive least squares with forgetting for the observed trajectory's weights w-hat.

One matrix P serves every DoF (they share the regressor Psi(t_k)). Forgetting
is per ``phase_unit`` of phase and limited so that trace(P) stays within
``rls_max_trace`` * M (trace(P - g p^T) <= trace(P)): P cannot wind up in the
directions of basis functions the movement has not reached yet, nor explode
after a long gap between samples.
"""

from __future__ import annotations

import numpy as np

from .twins import compiled_twin


def rls_update(model, settings, state, psi, step, y):
    """Update ``state.rls_covariance`` and ``state.target_weights`` with ``y`` (D,) at regressor ``psi`` (M,)."""
    covariance = state.rls_covariance
    # lambda = forgetting_factor^(step / phase_unit), so that trace(P / lambda) <= rls_max_trace M
    forgetting = min(1.0, max(settings.forgetting_factor ** (step / settings.phase_unit),
                              covariance.trace() / (settings.rls_max_trace * len(psi))))
    p_psi = covariance @ psi
    # g = P Psi^T / (lambda + Psi P Psi^T)
    gain = p_psi / (forgetting + psi @ p_psi)
    # P <- (P - g Psi P) / lambda, kept exactly symmetric
    updated = covariance - np.outer(gain, p_psi)
    covariance[:] = (0.5 / forgetting) * (updated + updated.T)
    # w-hat <- w-hat + g (y - Psi w-hat)   (P_k Psi^T equals the gain)
    target_weights = state.target_weights
    residual = y - target_weights @ psi
    target_weights += residual[:, None] * gain


@compiled_twin
def rls_update_compiled(model, settings, state, psi, step, y):
    """Update ``state.rls_covariance`` and ``state.target_weights`` with ``y`` (D,) at regressor ``psi`` (M,)."""
    covariance = state.rls_covariance
    # lambda = forgetting_factor^(step / phase_unit), so that trace(P / lambda) <= rls_max_trace M
    forgetting = min(1.0, max(settings.forgetting_factor ** (step / settings.phase_unit),
                              np.trace(covariance) / (settings.rls_max_trace * psi.size)))
    p_psi = covariance @ psi
    # g = P Psi^T / (lambda + Psi P Psi^T)
    gain = p_psi / (forgetting + psi @ p_psi)
    # P <- (P - g Psi P) / lambda, kept exactly symmetric
    updated = covariance - np.outer(gain, p_psi)
    covariance[:, :] = (0.5 / forgetting) * (updated + updated.T)
    # w-hat <- w-hat + g (y - Psi w-hat)
    target_weights = state.target_weights
    for d in range(y.size):
        residual = y[d] - target_weights[d] @ psi
        target_weights[d] += residual * gain
