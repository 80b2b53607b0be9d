"""The predicted distribution on the horizon grid: mean Psi_h mu', variance diag(Psi_h Sigma' Psi_h^T) + Sigma_y."""

from __future__ import annotations

import numpy as np

from .twins import compiled_twin


def horizon_distribution(horizon_basis, observation_variance, weight_mean, weight_covariance):
    """Mean and variance, each (T, D), of the weights (D, M) and covariance blocks (D, M, M) on the horizon."""
    # diag(Psi_h Sigma_d Psi_h^T) per DoF
    variance = np.einsum("dtm,tm->td", horizon_basis @ weight_covariance, horizon_basis)
    # mean Psi_h mu_d; variance clipped at 0 against rounding, plus the observation noise
    return horizon_basis @ weight_mean.T, np.maximum(variance, 0.0) + observation_variance


def horizon(model, weight_mean, weight_covariance, horizon_mean, horizon_variance):
    """Write the mean and variance (T, D) on the horizon of the predicted weight distribution."""
    horizon_mean[:], horizon_variance[:] = horizon_distribution(model.horizon_basis, model.observation_variance,
                                                                weight_mean, weight_covariance)


@compiled_twin
def horizon_compiled(model, weight_mean, weight_covariance, horizon_mean, horizon_variance):
    """Write the mean and variance (T, D) on the horizon of the predicted weight distribution."""
    n_dofs, n_basis = weight_mean.shape
    # The upper triangle of each Sigma_d, packed as the pairs of model.horizon_pairs
    packed = np.empty((model.horizon_pairs.shape[1], n_dofs))
    for d in range(n_dofs):
        p = 0
        for m in range(n_basis):
            for k in range(m, n_basis):
                packed[p, d] = weight_covariance[d, m, k]
                p += 1
    # mean Psi_h mu_d; diag(Psi_h Sigma_d Psi_h^T) = sum_{m <= k} (2 - [m = k]) Psi_m Psi_k Sigma_mk
    horizon_mean[:, :] = model.horizon_basis @ weight_mean.T
    horizon_variance[:, :] = model.horizon_pairs @ packed
    # clipped at 0 against rounding, plus the observation noise
    for t in range(horizon_variance.shape[0]):
        for d in range(n_dofs):
            horizon_variance[t, d] = max(horizon_variance[t, d], 0.0) + model.observation_variance[d]
