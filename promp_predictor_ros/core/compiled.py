"""The library method's per-sample update as one numba-compiled function.

:meth:`LibraryPredictor.update <promp_predictor_ros.core.predictors.LibraryPredictor.update>`
runs either its numpy code or :func:`library_step`, which does the same
arithmetic (Eqs. 5-15 and the horizon) in one call: the numpy version spends
most of its time in the overhead of ~100 small numpy calls, not in the
arithmetic. Two shortcuts keep the FLOPs down, both exact:

* the rows of the conditioning at the centers use ``Psi_c Sigma_n`` and
  ``Psi_c Sigma_n Psi_c^T``, precomputed per primitive
  (:func:`center_products`), so that ``Psi_c Sigma_f`` and
  ``Psi_c Sigma_f Psi_c^T`` of the blend are sums over primitives;
* the horizon variance ``diag(Psi_h Sigma Psi_h^T)`` is one matrix product of
  the products of basis pairs (:func:`basis_pair_products`) with the packed
  upper triangles of the per-DoF covariances.

numba is imported when this module is; the predictors import it only when the
compiled kernel is asked for, and fall back to numpy when numba is missing.
The compiled code is cached on disk (numba's ``cache=True``), so only the
first process after an install pays the compile; ``LibraryPredictor`` runs it
once when it is built, so that no real sample waits for it.
"""

from __future__ import annotations

import numba
import numpy as np

#: Index of the first scalar setting in the ``settings`` vector of :func:`library_step`.
(FORGETTING_FACTOR, FIT_FORGETTING_FACTOR, APPROACH_DECAY, CONTINUITY_WEIGHT, SCALE_PENALTY,
 SCALE_PENALTY_TARGET, SCALE_PRIOR_STD, SHIFT_PRIOR_STD, NOISE_GROWTH, BASIS_VARIANCE, PHASE_UNIT,
 RLS_MAX_TRACE, MAX_NOISE_EXPONENT) = range(13)
N_SETTINGS = 13


def center_products(center_basis, blocks):
    """``Psi_c Sigma_n`` and ``Psi_c Sigma_n Psi_c^T`` for every primitive and DoF.

    Parameters
    ----------
    center_basis : ndarray, shape (M, M)
        Row m is Psi(c_m).
    blocks : ndarray, shape (N, D, M, M)
        Per-DoF blocks of the primitive weight covariances.

    Returns
    -------
    cross, gram : ndarray, shape (N, D, M, M) each
    """
    cross = np.ascontiguousarray(center_basis @ blocks)
    gram = np.ascontiguousarray(cross @ center_basis.T)
    return cross, gram


def basis_pair_products(horizon_basis):
    """Products Psi_m(z_t) Psi_k(z_t) of every basis pair m <= k on the horizon, shape (T, M (M + 1) / 2).

    The pair (m, k), m < k, counts twice, so that its product with the packed
    upper triangle of a symmetric Sigma is diag(Psi Sigma Psi^T).
    """
    upper_m, upper_k = np.triu_indices(horizon_basis.shape[1])
    pairs = horizon_basis[:, upper_m] * horizon_basis[:, upper_k]
    pairs[:, upper_m != upper_k] *= 2.0
    return np.ascontiguousarray(pairs)


@numba.njit(cache=True, nogil=True)
def library_step(phase, step, y, settings,
                 centers, center_basis, means, blocks, center_means, center_variances, center_cross,
                 center_gram, horizon_basis, horizon_pairs, data_scale, noise_base_variance, target_variance,
                 observation_variance,
                 rls_covariance, target_weights, confidence_sum, fit_information, fit_vector,
                 scale, shift, contributions, weight_mean, weight_covariance, horizon_mean, horizon_variance):
    """One update of the library method; the same arithmetic as the numpy code of ``LibraryPredictor.update``.

    ``settings`` holds the scalar parameters at the indices named in this
    module. The state arrays (``rls_covariance`` to ``fit_vector``) are updated
    in place and the outputs (``scale`` to ``horizon_variance``) are written in
    place; shapes as the attributes of ``LibraryPredictor`` and ``Prediction``.
    """
    n_prims, n_dofs, n_basis = means.shape
    horizon = horizon_basis.shape[0]

    # Psi(t_k): normalized Gaussians (RBFBasis).
    psi = np.empty(n_basis)
    for m in range(n_basis):
        distance = phase - centers[m]
        psi[m] = distance * distance * -0.5 / settings[BASIS_VARIANCE]
    psi = np.exp(psi - psi.max())
    psi /= psi.sum()

    # Eq. 5: RLS with forgetting, limited so that trace(P) stays within RLS_MAX_TRACE * M.
    forgetting = min(1.0, max(settings[FORGETTING_FACTOR] ** (step / settings[PHASE_UNIT]),
                              np.trace(rls_covariance) / (settings[RLS_MAX_TRACE] * n_basis)))
    p_psi = rls_covariance @ psi
    gain = p_psi / (forgetting + psi @ p_psi)
    updated = rls_covariance - np.outer(gain, p_psi)
    rls_covariance[:, :] = (0.5 / forgetting) * (updated + updated.T)
    for d in range(n_dofs):
        residual = y[d] - target_weights[d] @ psi
        target_weights[d] += residual * gain

    # Eq. 6: confidence; Eq. 7: approach.
    confidence_sum += psi
    approach = confidence_sum / confidence_sum.sum() * np.exp(-settings[APPROACH_DECAY] * np.abs(phase - centers))
    approach_squared = approach * approach

    # Eq. 8: the (u, v) fit of every (n, d), accumulated with forgetting.
    continuity = settings[CONTINUITY_WEIGHT] ** 2
    fit_forgetting = settings[FIT_FORGETTING_FACTOR] ** (step / settings[PHASE_UNIT])
    weight = step / settings[PHASE_UNIT]
    approach_total = approach_squared.sum()
    for d in range(n_dofs):
        penalty = (settings[SCALE_PENALTY] * data_scale[d]) ** 2
        weighted_targets = approach_squared * target_weights[d]
        target_sum = weighted_targets.sum()
        for n in range(n_prims):
            mean = means[n, d]
            expected_now = mean @ psi
            squares = (mean * mean) @ approach_squared
            sums = mean @ approach_squared
            products = mean @ weighted_targets
            expected_continuity = continuity * expected_now
            information = fit_information[n, d]
            vector = fit_vector[n, d]
            off_diagonal = fit_forgetting * information[0, 1] + weight * (sums + expected_continuity)
            information[0, 0] = fit_forgetting * information[0, 0] + weight * (
                squares + expected_continuity * expected_now + penalty)
            information[0, 1] = off_diagonal
            information[1, 0] = off_diagonal
            information[1, 1] = fit_forgetting * information[1, 1] + weight * (approach_total + continuity)
            vector[0] = fit_forgetting * vector[0] + weight * (
                products + expected_continuity * y[d] + penalty * settings[SCALE_PENALTY_TARGET])
            vector[1] = fit_forgetting * vector[1] + weight * (target_sum + continuity * y[d])
            determinant = information[0, 0] * information[1, 1] - information[0, 1] * information[1, 0]
            scale[n, d] = (information[1, 1] * vector[0] - information[0, 1] * vector[1]) / determinant
            shift[n, d] = (information[0, 0] * vector[1] - information[1, 0] * vector[0]) / determinant

    # Eqs. 9-11: log-likelihood of the target values Psi(c_m) w-hat at the centers; Eq. 10's prior.
    target_values = target_weights @ center_basis.T                 # (D, M)
    log_posterior = np.zeros((n_prims, n_basis))
    for n in range(n_prims):
        log_prior = 0.0
        for d in range(n_dofs):
            scale_error = (scale[n, d] - 1.0) / settings[SCALE_PRIOR_STD]
            shift_error = shift[n, d] / (settings[SHIFT_PRIOR_STD] * data_scale[d])
            log_prior += scale_error * scale_error + shift_error * shift_error
            for m in range(n_basis):
                variance = scale[n, d] ** 2 * center_variances[n, d, m] + target_variance[d]
                misfit = target_values[d, m] - (scale[n, d] * center_means[n, d, m] + shift[n, d])
                log_posterior[n, m] += misfit * misfit / variance + np.log(variance)
        log_posterior[n] = -0.5 * log_posterior[n] - 0.5 * log_prior
    for m in range(n_basis):
        column = log_posterior[:, m]
        column = np.exp(column - column.max())
        log_posterior[:, m] = column / column.sum()                 # now the posterior, (N, M)

    # Eq. 12, with the evidence of the centers already reached (a prefix: the centers are sorted).
    n_past = 0
    while n_past < n_basis and centers[n_past] <= phase:
        n_past += 1
    evidence = approach.copy()
    if n_past > 0:
        evidence[n_past:] = 0.0
    contributions[:] = log_posterior @ evidence
    contributions /= contributions.sum()

    # Eqs. 13-14 and 15, per DoF: blend, then condition on the n_past target values and on y.
    # Explicit loops: numba allocates a temporary for every array expression.
    n_rows = n_past + 1
    noise_growth = np.minimum(settings[NOISE_GROWTH] * (phase - centers[:n_past]), settings[MAX_NOISE_EXPONENT])
    packed = np.empty((horizon_pairs.shape[1], n_dofs))
    blend_mean = np.empty(n_basis)
    blend_cov = np.empty((n_basis, n_basis))
    cross = np.empty((n_rows, n_basis))                             # Psi Sigma_f, then L^-1 Psi Sigma_f
    innovation = np.empty((n_rows, n_rows))                         # Psi Sigma_f Psi^T + Sigma_y
    residual = np.empty(n_rows)
    factor = np.zeros((n_rows, n_rows))
    for d in range(n_dofs):
        blend_mean[:] = 0.0
        blend_cov[:, :] = 0.0
        cross[:, :] = 0.0
        innovation[:, :] = 0.0
        for n in range(n_prims):
            mean_scale = contributions[n] * scale[n, d]
            mean_shift = contributions[n] * shift[n, d]
            coefficient = mean_scale * mean_scale
            for m in range(n_basis):
                blend_mean[m] += mean_scale * means[n, d, m] + mean_shift
                for k in range(n_basis):
                    blend_cov[m, k] += coefficient * blocks[n, d, m, k]
            for i in range(n_past):
                for k in range(n_basis):
                    cross[i, k] += coefficient * center_cross[n, d, i, k]
                for j in range(n_past):
                    innovation[i, j] += coefficient * center_gram[n, d, i, j]
        for k in range(n_basis):
            total = 0.0
            for m in range(n_basis):
                total += psi[m] * blend_cov[m, k]
            cross[n_past, k] = total
        for i in range(n_rows):
            total = 0.0
            for k in range(n_basis):
                total += cross[i, k] * psi[k]
            innovation[i, n_past] = innovation[n_past, i] = total
        for i in range(n_past):
            innovation[i, i] += noise_base_variance[d] * np.exp(noise_growth[i])
        innovation[n_past, n_past] += observation_variance[d]
        for i in range(n_past):
            total = 0.0
            for m in range(n_basis):
                total += center_basis[i, m] * blend_mean[m]
            residual[i] = target_values[d, i] - total
        total = 0.0
        for m in range(n_basis):
            total += psi[m] * blend_mean[m]
        residual[n_past] = y[d] - total
        # S = L L^T; A = L^-1 Psi Sigma_f and a = L^-1 residual by forward substitution.
        _cholesky(innovation, factor)
        for i in range(n_rows):
            for j in range(i):
                coefficient = factor[i, j]
                for k in range(n_basis):
                    cross[i, k] -= coefficient * cross[j, k]
                residual[i] -= coefficient * residual[j]
            inverse_pivot = 1.0 / factor[i, i]
            for k in range(n_basis):
                cross[i, k] *= inverse_pivot
            residual[i] *= inverse_pivot
        # mu' = mu_f + A^T a, Sigma' = Sigma_f - A^T A (symmetrized).
        for m in range(n_basis):
            total = 0.0
            for i in range(n_rows):
                total += residual[i] * cross[i, m]
            weight_mean[d, m] = blend_mean[m] + total
        explained = cross.T @ cross
        p = 0
        for m in range(n_basis):
            for k in range(m, n_basis):
                value = 0.5 * ((blend_cov[m, k] - explained[m, k]) + (blend_cov[k, m] - explained[k, m]))
                weight_covariance[d, m, k] = weight_covariance[d, k, m] = value
                packed[p, d] = value
                p += 1

    # The horizon: mean Psi_h mu', variance diag(Psi_h Sigma' Psi_h^T) plus the observation noise.
    horizon_mean[:, :] = horizon_basis @ weight_mean.T
    horizon_variance[:, :] = horizon_pairs @ packed
    for t in range(horizon):
        for d in range(n_dofs):
            horizon_variance[t, d] = max(horizon_variance[t, d], 0.0) + observation_variance[d]


@numba.njit(cache=True, nogil=True)
def _cholesky(matrix, factor):
    """Write the lower Cholesky factor of the symmetric positive definite ``matrix`` into ``factor``.

    Only the lower triangle of ``factor`` is written (its upper one stays as it is).
    """
    size = matrix.shape[0]
    for j in range(size):
        total = matrix[j, j]
        for k in range(j):
            total -= factor[j, k] * factor[j, k]
        if not total > 0.0:
            raise np.linalg.LinAlgError("the innovation matrix of Eq. 15 is not positive definite")
        pivot = np.sqrt(total)
        factor[j, j] = pivot
        for i in range(j + 1, size):
            total = matrix[i, j]
            for k in range(j):
                total -= factor[i, k] * factor[j, k]
            factor[i, j] = total / pivot


def settings_vector(params, basis_variance, phase_unit, rls_max_trace, max_noise_exponent):
    """The scalar settings of :func:`library_step` from the library method's parameters."""
    settings = np.empty(N_SETTINGS)
    settings[FORGETTING_FACTOR] = params["forgetting_factor"]
    settings[FIT_FORGETTING_FACTOR] = params["fit_forgetting_factor"]
    settings[APPROACH_DECAY] = params["approach_decay"]
    settings[CONTINUITY_WEIGHT] = params["continuity_weight"]
    settings[SCALE_PENALTY] = params["scale_penalty"]
    settings[SCALE_PENALTY_TARGET] = params["scale_penalty_target"]
    settings[SCALE_PRIOR_STD] = params["scale_prior_std"]
    settings[SHIFT_PRIOR_STD] = params["shift_prior_std"]
    settings[NOISE_GROWTH] = params["noise_growth"]
    settings[BASIS_VARIANCE] = basis_variance
    settings[PHASE_UNIT] = phase_unit
    settings[RLS_MAX_TRACE] = rls_max_trace
    settings[MAX_NOISE_EXPONENT] = max_noise_exponent
    return settings
