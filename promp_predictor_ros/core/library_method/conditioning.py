"""Eqs. 13-15: the blend of the fitted primitives in time, conditioned on the recent target values and on y.

The primitives are blended in time, each at its own phase z_n of the sample:
:func:`align_in_time` places them on one time axis, the blend's phase
z = sum_n d_n z_n (its time map is the contributions' mixture of the
primitives' durations). Primitive n at the blend's phase c is at its own phase
rho_n c, rho_n = z_n / z: its mean is moved onto the blend's axis by
interpolation at the centers, mu'_n = Psi_c^-1 Psi(rho_n c) mu_n, and the
target values at the blend's centers are sum_n d_n Psi(rho_n c) w-hat_n (each
primitive's estimate of the observed trajectory at those times). The
covariances stay as they are on their own axes (their time alignment would
cost M^3 per primitive and DoF each sample). A primitive whose d_n is below
NEGLIGIBLE_CONTRIBUTION stays unmoved and out of the target values (it weighs
nothing in the blend). When every z_n is the same (the
known-phase mode) nothing moves: z is that phase, mu'_n = mu_n, and the target
values are those of the (then identical) w-hat_n.

Eqs. 13-14 blend, per DoF, mu_f = sum_n d_n (u_n mu_n + v_n) and
Sigma_f = sum_n (d_n u_n)^2 Sigma_n. Eq. 15 conditions the blend (Eq. 2 with
several via-points) on the target values Psi(c_m) w-hat at the centers already
reached, each with the variance r1 e^{r2 (t_k - c_m)} that grows with its age,
and on the last observation y with the observation noise.

The compiled twin forms the rows at the centers from the precomputed
Psi_c Sigma_n and Psi_c Sigma_n Psi_c^T, whose blends are sums over the
primitives, and solves with a forward substitution; the numpy one inverts the
Cholesky factors of the innovations with LAPACK's dtrtri. Both are exact.

Both bound the jitter that keeps the solve safe the same way: a via-point's
variance is at least MIN_NOISE_RATIO times the prior's variance Psi Sigma Psi^T
at that point. This never acts on the noise of Eq. 15 for ordinary input; it
acts where the blend is many orders of magnitude wider than the noise (a fit
scaled by a sample far outside the library), and there bounds the condition
number of the innovation S, scaled to a unit diagonal, by K / MIN_NOISE_RATIO,
so that its Cholesky factorization cannot fail for a positive semi-definite
prior. Should it fail nonetheless (a library whose covariances are not positive
semi-definite), the update raises LinAlgError and the predictor is unchanged.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from ..basis import normalized_gaussians
from .basis_row import normalized_row
from .contributions import reached_centers
from .twins import compiled_twin

#: A via-point's variance is at least this fraction of the prior's variance at it (see the module's docstring).
MIN_NOISE_RATIO = 1e-10
#: A primitive's contribution d_n below which :func:`align_in_time` leaves it unmoved and out of the target values.
NEGLIGIBLE_CONTRIBUTION = 1e-12
#: The compiled Eq. 14 leaves out a primitive whose (d_n u_n)^2 is below this: far below the rounding of the sum
#: it would join, and its products would be subnormal numbers, which cost the CPU about 100 times a normal one.
NEGLIGIBLE_COVARIANCE_WEIGHT = 1e-200


def blend(contributions, scale, shift, means, blocks):
    """Eqs. 13-14: the weighted sum of the scaled and shifted primitives, per DoF.

    Parameters
    ----------
    contributions : ndarray, shape (N,)
        d_n.
    scale, shift : ndarray, shape (N, D)
        u_n and v_n per DoF.
    means : ndarray, shape (N, D, M)
        Primitive weight means.
    blocks : ndarray, shape (N, D, M, M)
        Per-DoF blocks of the primitive weight covariances.

    Returns
    -------
    mean : ndarray, shape (D, M)
        mu_f = sum_n d_n (u_n mu_n + v_n) (a shift v in weights is a shift v in value).
    covariance : ndarray, shape (D, M, M)
        Sigma_f = sum_n (d_n u_n)^2 Sigma_n.
    """
    # Eq. 13: mu_f = sum_n d_n (u_n mu_n + v_n)
    mean = np.einsum("n,ndm->dm", contributions, scale[..., None] * means + shift[..., None])
    # Eq. 14: Sigma_f = sum_n (d_n u_n)^2 Sigma_n
    covariance = np.einsum("nd,ndmk->dmk", (contributions[:, None] * scale) ** 2, blocks)
    return mean, covariance


def condition(mean, covariance, rows, values, noise):
    """Eq. 2 with several via-points, batched over DoFs.

    Parameters
    ----------
    mean : ndarray, shape (D, M)
    covariance : ndarray, shape (D, M, M)
    rows : ndarray, shape (K, M)
        Basis rows Psi of the via-points (shared by all DoFs); a zero row is
        no observation.
    values : ndarray, shape (D, K)
    noise : ndarray, shape (D, K)
        Variance of each via-point (Sigma_y diagonal).

    Returns
    -------
    mean, covariance : the posterior, shapes (D, M) and (D, M, M).

    Notes
    -----
    K = Sigma Psi^T (Sigma_y + Psi Sigma Psi^T)^-1, mu' = mu + K (y - Psi mu),
    Sigma' = Sigma - K Psi Sigma, computed with the Cholesky factor L of the
    innovation S = Sigma_y + Psi Sigma Psi^T (S is positive definite: Sigma_y is).
    Sigma_y is taken at least MIN_NOISE_RATIO diag(Psi Sigma Psi^T).
    """
    cross = rows @ covariance                                      # Psi Sigma, (D, K, M)
    # S = Sigma_y + Psi Sigma Psi^T
    innovation = cross @ rows.T
    diagonal = innovation.reshape(len(innovation), -1)[:, ::len(rows) + 1]      # a view of diag(S)
    diagonal += np.maximum(noise, MIN_NOISE_RATIO * diagonal)
    # S = L L^T; A = L^-1 Psi Sigma and a = L^-1 (y - Psi mu)
    inverse_factor = _inverse_cholesky_factors(innovation)
    whitened = inverse_factor @ cross                              # A, (D, K, M)
    residual = inverse_factor @ (values - mean @ rows.T)[..., None]        # a, (D, K, 1)
    whitened_t = np.swapaxes(whitened, 1, 2)
    # mu' = mu + A^T a, Sigma' = Sigma - A^T A (symmetrized)
    posterior_mean = mean + (whitened_t @ residual)[..., 0]
    posterior_cov = covariance - whitened_t @ whitened
    return posterior_mean, 0.5 * (posterior_cov + np.swapaxes(posterior_cov, 1, 2))


def _inverse_cholesky_factors(matrices):
    """L^-1 for each symmetric positive definite matrix S = L L^T of a stack (B, K, K).

    numpy factors the whole stack in one call; LAPACK's triangular inverse
    (dtrtri) then takes a fraction of the time of a general solve.
    """
    factors = np.linalg.cholesky(matrices)
    inverses = np.empty_like(factors)
    for i, factor in enumerate(factors):
        inverses[i], info = lapack.dtrtri(factor, lower=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"singular Cholesky factor (dtrtri info {info})")
    return inverses


def align_in_time(model, settings, state, phases, psi, target_values, contributions, blend_phase, blend_psi,
                  blend_values, aligned_means):
    """Write the blend's phase z (1,) into ``blend_phase``, Psi(z) (M,) into ``blend_psi``, the target values at the
    blend's centers (D, M) into ``blend_values`` and mu'_n (N, D, M) into ``aligned_means``."""
    if (phases == phases[0]).all():
        blend_phase[0] = phases[0]
        blend_psi[:] = psi[0]
        blend_values[:] = target_values[0]
        aligned_means[:] = model.means
        return
    blend_phase[0] = contributions @ phases
    blend_psi[:] = normalized_gaussians(blend_phase[0], model.centers, settings.basis_variance)[0]
    # rho_n = z_n / z (1 where z <= 0: no time scaling is defined)
    ratio = phases / blend_phase[0] if blend_phase[0] > 0 else np.ones_like(phases)
    # Psi(rho_n c_m): row m of primitive n, (N, M, M)
    rows = normalized_gaussians((ratio[:, None] * model.centers).reshape(-1), model.centers,
                                settings.basis_variance).reshape(len(phases), len(model.centers), -1)
    aligned_means[:] = np.einsum("jk,nkm,ndm->ndj", model.center_inverse, rows, model.means)
    # unmoved: rho_n = 1, or a contribution too small to count (its target values are left out)
    unmoved = (ratio == 1.0) | (contributions < NEGLIGIBLE_CONTRIBUTION)
    aligned_means[unmoved] = model.means[unmoved]
    rows[ratio == 1.0] = model.center_basis
    counted = np.where(contributions < NEGLIGIBLE_CONTRIBUTION, 0.0, contributions)
    blend_values[:] = np.einsum("n,nkm,ndm->dk", counted, rows, state.target_weights)


@compiled_twin
def align_in_time_compiled(model, settings, state, phases, psi, target_values, contributions, blend_phase, blend_psi,
                           blend_values, aligned_means):
    """Write the blend's phase z (1,) into ``blend_phase``, Psi(z) (M,) into ``blend_psi``, the target values at the
    blend's centers (D, M) into ``blend_values`` and mu'_n (N, D, M) into ``aligned_means``."""
    n_prims, n_dofs, n_basis = model.means.shape
    uniform = True
    for n in range(1, n_prims):
        uniform = uniform and phases[n] == phases[0]
    if uniform:
        blend_phase[0] = phases[0]
        blend_psi[:] = psi[0]
        blend_values[:, :] = target_values[0]
        aligned_means[:, :, :] = model.means
        return
    blend = 0.0
    for n in range(n_prims):
        blend += contributions[n] * phases[n]
    blend_phase[0] = blend
    normalized_row(model.centers, settings.basis_variance, blend, blend_psi)
    blend_values[:, :] = 0.0
    rows = np.empty((n_basis, n_basis))
    values = np.empty(n_basis)
    for n in range(n_prims):
        # rho_n = z_n / z (1 where z <= 0: no time scaling is defined)
        ratio = phases[n] / blend if blend > 0 else 1.0
        if ratio == 1.0 or contributions[n] < NEGLIGIBLE_CONTRIBUTION:
            aligned_means[n, :, :] = model.means[n]
            if contributions[n] < NEGLIGIBLE_CONTRIBUTION:
                continue
            rows[:, :] = model.center_basis
        else:
            for m in range(n_basis):                               # Psi(rho_n c_m)
                normalized_row(model.centers, settings.basis_variance, ratio * model.centers[m], rows[m])
            for d in range(n_dofs):
                # mu'_n = Psi_c^-1 Psi(rho_n c) mu_n
                for m in range(n_basis):
                    total = 0.0
                    for k in range(n_basis):
                        total += rows[m, k] * model.means[n, d, k]
                    values[m] = total
                for m in range(n_basis):
                    total = 0.0
                    for k in range(n_basis):
                        total += model.center_inverse[m, k] * values[k]
                    aligned_means[n, d, m] = total
        for d in range(n_dofs):
            # sum_n d_n Psi(rho_n c) w-hat_n
            for m in range(n_basis):
                total = 0.0
                for k in range(n_basis):
                    total += rows[m, k] * state.target_weights[n, d, k]
                blend_values[d, m] += contributions[n] * total


def blend_and_condition(model, settings, phase, blend_psi, y, blend_values, contributions, scale, shift,
                        aligned_means, weight_mean, weight_covariance):
    """Write the conditioned blend's weight mean (D, M) and covariance blocks (D, M, M)."""
    blend_mean, blend_cov = blend(contributions, scale, shift, aligned_means, model.blocks)
    past = model.centers <= phase
    # The via-points: Psi(c_m) for c_m <= t_k, then Psi(t_k).
    rows = np.vstack([model.center_basis[past], blend_psi[None, :]])         # (K, M)
    # Eq. 15: variance r1 e^{r2 (t_k - c_m)} at the centers, Sigma_y at y
    noise = np.empty((len(y), len(rows)))
    growth = np.minimum(settings.noise_growth * (phase - model.centers[past]), settings.max_noise_exponent)
    noise[:, :-1] = model.noise_base_variance[:, None] * np.exp(growth)[None, :]
    noise[:, -1] = model.observation_variance
    values = np.concatenate([blend_values[:, past], y[:, None]], axis=1)
    weight_mean[:], weight_covariance[:] = condition(blend_mean, blend_cov, rows, values, noise)


@compiled_twin
def blend_and_condition_compiled(model, settings, phase, blend_psi, y, blend_values, contributions, scale, shift,
                                 aligned_means, weight_mean, weight_covariance):
    """Write the conditioned blend's weight mean (D, M) and covariance blocks (D, M, M)."""
    n_prims, n_dofs, n_basis = model.means.shape
    n_past = reached_centers(model.centers, phase)
    n_rows = n_past + 1
    # Eq. 15: r2 (t_k - c_m), capped
    noise_growth = np.minimum(settings.noise_growth * (phase - model.centers[:n_past]),
                              settings.max_noise_exponent)
    # Explicit loops: numba allocates a temporary for every array expression.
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
                # Eq. 13: mu_f = sum_n d_n (u_n mu_n + v_n)
                blend_mean[m] += mean_scale * aligned_means[n, d, m] + mean_shift
            if coefficient < NEGLIGIBLE_COVARIANCE_WEIGHT:
                continue
            for m in range(n_basis):
                # Eq. 14: Sigma_f = sum_n (d_n u_n)^2 Sigma_n
                for k in range(n_basis):
                    blend_cov[m, k] += coefficient * model.blocks[n, d, m, k]
            # Psi_c Sigma_f and Psi_c Sigma_f Psi_c^T at the reached centers, as sums over n
            for i in range(n_past):
                for k in range(n_basis):
                    cross[i, k] += coefficient * model.center_cross[n, d, i, k]
                for j in range(i, n_past):
                    innovation[i, j] += coefficient * model.center_gram[n, d, i, j]
        for i in range(n_past):
            for j in range(i):
                innovation[i, j] = innovation[j, i]
        # The row of y: Psi(t_k) Sigma_f and its products with every row
        cross[n_past, :] = 0.0
        for m in range(n_basis):
            weight = blend_psi[m]
            for k in range(n_basis):
                cross[n_past, k] += weight * blend_cov[m, k]
        for i in range(n_rows):
            total = 0.0
            for k in range(n_basis):
                total += cross[i, k] * blend_psi[k]
            innovation[i, n_past] = innovation[n_past, i] = total
        # S = Psi Sigma_f Psi^T + Sigma_y: r1 e^{r2 (t_k - c_m)} at the centers, Sigma_y at y, each at least
        # MIN_NOISE_RATIO times the prior variance Psi Sigma_f Psi^T at its point
        for i in range(n_past):
            innovation[i, i] += max(model.noise_base_variance[d] * np.exp(noise_growth[i]),
                                    MIN_NOISE_RATIO * innovation[i, i])
        innovation[n_past, n_past] += max(model.observation_variance[d], MIN_NOISE_RATIO * innovation[n_past, n_past])
        # y - Psi mu_f
        for i in range(n_past):
            total = 0.0
            for m in range(n_basis):
                total += model.center_basis[i, m] * blend_mean[m]
            residual[i] = blend_values[d, i] - total
        total = 0.0
        for m in range(n_basis):
            total += blend_psi[m] * blend_mean[m]
        residual[n_past] = y[d] - total
        # S = L L^T; A = L^-1 Psi Sigma_f and a = L^-1 (y - Psi mu_f) by forward substitution
        cholesky_factor(innovation, factor)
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
        # mu' = mu_f + A^T a
        for m in range(n_basis):
            weight_mean[d, m] = blend_mean[m]
        for i in range(n_rows):
            coefficient = residual[i]
            for m in range(n_basis):
                weight_mean[d, m] += coefficient * cross[i, m]
        # Sigma' = Sigma_f - A^T A (its upper triangle, mirrored)
        explained = cross.T @ cross
        for m in range(n_basis):
            for k in range(m, n_basis):
                weight_covariance[d, m, k] = weight_covariance[d, k, m] = blend_cov[m, k] - explained[m, k]


@compiled_twin
def cholesky_factor(matrix, factor):
    """Write the lower Cholesky factor of the symmetric positive definite ``matrix`` into ``factor``.

    Only the lower triangle of ``factor`` is written (its upper one stays as it is).
    """
    size = matrix.shape[0]
    for j in range(size):
        total = matrix[j, j]
        for k in range(j):
            total -= factor[j, k] * factor[j, k]
        if not total > 0.0:
            raise np.linalg.LinAlgError("the innovation matrix of Eq. 15 is not positive definite (are the "
                                        "library's covariances positive semi-definite?)")
        pivot = np.sqrt(total)
        factor[j, j] = pivot
        for i in range(j + 1, size):
            total = matrix[i, j]
            for k in range(j):
                total -= factor[i, k] * factor[j, k]
            factor[i, j] = total / pivot
