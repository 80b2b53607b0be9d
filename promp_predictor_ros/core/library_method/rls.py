"""Eq. 5: recursive least squares with forgetting for the observed trajectory's weights w-hat.

Each primitive keeps its own w-hat_n and P_n, on its own time axis: the
sample at its phase z_n (in the known-phase mode every z_n is the same, and so
is every w-hat_n). One P_n serves every DoF (they share the regressor
Psi(z_n)). Forgetting is per ``phase_unit`` of phase and limited so that
trace(P) stays within ``rls_max_trace`` * M (trace(P - g p^T) <= trace(P)): P
cannot wind up in the directions of basis functions the movement has not
reached yet, nor explode after a long gap between samples.
"""

from __future__ import annotations

import numpy as np

from .twins import compiled_twin


def rls_update(model, settings, state, psi, steps, y):
    """Update ``state.rls_covariance`` and ``state.target_weights`` with ``y`` (D,) at regressors ``psi`` (N, M)."""
    for n in range(len(psi)):
        covariance = state.rls_covariance[n]
        # lambda = forgetting_factor^(step / phase_unit), so that trace(P / lambda) <= rls_max_trace M
        forgetting = min(1.0, max(settings.forgetting_factor ** (steps[n] / settings.phase_unit),
                                  covariance.trace() / (settings.rls_max_trace * len(psi[n]))))
        p_psi = covariance @ psi[n]
        # g = P Psi^T / (lambda + Psi P Psi^T)
        gain = p_psi / (forgetting + psi[n] @ p_psi)
        # P <- (P - g Psi P) / lambda, kept exactly symmetric
        updated = covariance - np.outer(gain, p_psi)
        covariance[:] = (0.5 / forgetting) * (updated + updated.T)
        # w-hat <- w-hat + g (y - Psi w-hat)   (P_k Psi^T equals the gain)
        target_weights = state.target_weights[n]
        residual = y - target_weights @ psi[n]
        target_weights += residual[:, None] * gain


@compiled_twin
def rls_update_compiled(model, settings, state, psi, steps, y):
    """Update ``state.rls_covariance`` and ``state.target_weights`` with ``y`` (D,) at regressors ``psi`` (N, M)."""
    n_prims, n_basis = psi.shape
    # Explicit loops: numba allocates a temporary for every array expression.
    p_psi = np.empty(n_basis)
    updated = np.empty((n_basis, n_basis))
    for n in range(n_prims):
        covariance = state.rls_covariance[n]
        row = psi[n]
        trace = 0.0
        for m in range(n_basis):
            trace += covariance[m, m]
        # lambda = forgetting_factor^(step / phase_unit), so that trace(P / lambda) <= rls_max_trace M
        forgetting = min(1.0, max(settings.forgetting_factor ** (steps[n] / settings.phase_unit),
                                  trace / (settings.rls_max_trace * n_basis)))
        denominator = forgetting
        for m in range(n_basis):
            total = 0.0
            for k in range(n_basis):
                total += covariance[m, k] * row[k]
            p_psi[m] = total
            denominator += row[m] * total
        # g = P Psi^T / (lambda + Psi P Psi^T)
        gain = p_psi / denominator
        # P <- (P - g Psi P) / lambda, kept exactly symmetric
        for m in range(n_basis):
            for k in range(n_basis):
                updated[m, k] = covariance[m, k] - gain[m] * p_psi[k]
        half_inverse = 0.5 / forgetting
        for m in range(n_basis):
            for k in range(n_basis):
                covariance[m, k] = half_inverse * (updated[m, k] + updated[k, m])
        # w-hat <- w-hat + g (y - Psi w-hat)
        target_weights = state.target_weights[n]
        for d in range(y.size):
            residual = y[d]
            for m in range(n_basis):
                residual -= target_weights[d, m] * row[m]
            for m in range(n_basis):
                target_weights[d, m] += residual * gain[m]
