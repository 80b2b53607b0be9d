"""Eqs. 9-12: how much each fitted primitive explains the observed trajectory, d_n.

The target values Psi(c_m) w-hat at the centers are scored under each fitted
primitive u_n X_n + v_n (Eq. 9) with the variance of Eq. 11, the prior p(X'_n)
of Eq. 10 is a Gaussian on (u_n - 1, v_n), the posterior is normalized over the
primitives at each center, and Eq. 12 sums it over the centers already reached
(c_m <= t_k; ahead of t_k w-hat is the RLS extrapolation towards w_0 = 0, not
an observation), weighted by the approach coefficients. For D > 1 the
log-likelihoods of the DoFs add.

Each DoF of Eq. 10 is counted in units of its effective range
e_d = max(r_d, F max_j r_j), r_d the DoF's range in the library and
F = ``fit_scale_prior_range_floor`` (e_d = r_d at F = 0, as printed): the
target noise sigma_w-hat = ``target_noise`` e_d, the shift's prior width
``shift_prior_std`` e_d, and the scale's prior on the value it moves,
(u_n - 1) r_d / e_d. A joint that hardly moves next to the others then
counts its residuals and its scale no more than a joint of F times the
largest range, and cannot decide alone which primitive is rejected.

The normalization of Eq. 12 cancels any factor common to the approach
coefficients b_m = a_m e^{-r |t_k - c_m|}, so they are taken relative to the
nearest center c_j summed over: e^{-r (|t_k - c_m| - |t_k - c_j|)} = e^{-r |c_m - c_j|}
(all the centers summed over lie on one side of t_k). Far past the last center
(r |t_k - c_m| > 745) b_m itself underflows to 0 at every center.

Each primitive is weighed at its own time scaling: p(X'_n) of Eq. 10 gains the
log prior density of that time scaling, ``time_prior`` (N,) (0 in the
known-phase mode, where the phase is given); its target values are those
of its own w-hat_n (on its own time axis), and its centers reached and approach
coefficients are those of its own phase z_n. The posterior of Eq. 10 compares
the primitives at the same recency: each one's j-th most recently reached
center (j = 0 the nearest), normalized over the primitives that have reached
j + 1 centers, so that a primitive further along its own phase does not win
the centers the others have not reached yet. With every z_n the same (the
known-phase mode) the j-th most recent centers are one center and this is
Eq. 10 as printed.
"""

from __future__ import annotations

import math

import numpy as np

from .fit import effective_range_ratio
from .twins import compiled_twin


def primitive_contributions(model, settings, state, phases, time_prior, scale, shift, target_values, contributions):
    """Write Psi(c_m) w-hat_n (N, D, M) into ``target_values`` and d_n (N,) into ``contributions``."""
    target_values[:] = state.target_weights @ model.center_basis.T
    # e_d / r_d, e_d = max(r_d, F max_j r_j) the effective range of each DoF (1 at F = 0)
    widening = 1.0
    if settings.fit_scale_prior_range_floor > 0.0:
        widening = effective_range_ratio(model.data_scale, settings.fit_scale_prior_range_floor)
    # Eq. 9 at the centers: u_n Psi(c_m) mu_n + v_n; Eq. 11: u_n^2 Psi(c_m) Sigma_n Psi(c_m)^T + sigma_w-hat^2,
    # sigma_w-hat = target_noise e_d
    fitted_mean = scale[..., None] * model.center_means + shift[..., None]
    fitted_variance = scale[..., None] ** 2 * model.center_variances + (model.target_variance
                                                                        * widening ** 2)[:, None]
    # log N(Psi(c_m) w-hat | fitted mean, fitted variance) summed over the DoFs, up to its constant
    misfit = target_values - fitted_mean
    misfit *= misfit
    misfit /= fitted_variance
    misfit += np.log(fitted_variance)
    log_likelihood = -0.5 * misfit.sum(axis=1)
    # Eq. 10: log p(X'_n) = -((u_n - 1) r_d / (scale_prior_std e_d))^2 / 2 - (v_n / (shift_prior_std e_d))^2 / 2
    log_prior = -0.5 * (((scale - 1.0) / (settings.scale_prior_std * widening)) ** 2
                        + (shift / (settings.shift_prior_std * model.data_scale * widening)) ** 2).sum(axis=1)
    log_prior += time_prior
    # Column j of each primitive: its j-th most recently reached center (every center, in order, before the
    # first; the centers are sorted)
    n_basis = len(model.centers)
    n_past = np.count_nonzero(model.centers[None, :] <= phases[:, None], axis=1)
    lag = np.arange(n_basis)
    center = np.where((n_past > 0)[:, None], n_past[:, None] - 1 - lag, lag)       # (N, M)
    summed = center >= 0
    center = np.maximum(center, 0)
    # Eq. 10: p(X'_n | w-hat_m) = p(w-hat_m | X'_n) p(X'_n) / sum_j p(w-hat_m | X'_j) p(X'_j)
    log_posterior = np.take_along_axis(log_likelihood + log_prior[:, None], center, axis=1)
    log_posterior[~summed] = -np.inf
    top = log_posterior.max(axis=0, keepdims=True)
    posterior = np.exp(log_posterior - np.where(np.isfinite(top), top, 0.0))
    posterior /= np.maximum(posterior.sum(axis=0, keepdims=True), np.finfo(float).tiny)   # (N, M)
    # Eq. 12: d_n = sum_{c_m <= t_k} b_m p(X'_n | w-hat_m), normalized over n
    # b_m e^{r |t_k - c_j|} sum_i sum_k Psi_i(t_k) = sum_k Psi_m(t_k) e^{-r |c_m - c_j|}, c_j the nearest center
    # summed over
    evidence = state.confidence_sum * model.center_approach[np.maximum(n_past - 1, 0)]
    contributions[:] = (posterior * np.take_along_axis(evidence, center, axis=1)).sum(axis=1)
    contributions /= contributions.sum()


@compiled_twin
def primitive_contributions_compiled(model, settings, state, phases, time_prior, scale, shift, target_values,
                                     contributions):
    """Write Psi(c_m) w-hat_n (N, D, M) into ``target_values`` and d_n (N,) into ``contributions``."""
    n_prims, n_dofs = scale.shape
    n_basis = model.centers.size
    for n in range(n_prims):
        target_values[n, :, :] = state.target_weights[n] @ model.center_basis.T
    range_floor = settings.fit_scale_prior_range_floor * model.data_scale.max()
    log_posterior = np.zeros((n_prims, n_basis))
    for n in range(n_prims):
        log_prior = 0.0
        for d in range(n_dofs):
            # e_d / r_d, e_d = max(r_d, F max_j r_j) the effective range of the DoF (1 at F = 0)
            widening = 1.0
            if range_floor > model.data_scale[d]:
                widening = range_floor / model.data_scale[d]
            # Eq. 10: ((u_n - 1) r_d / (scale_prior_std e_d))^2 + (v_n / (shift_prior_std e_d))^2
            scale_error = (scale[n, d] - 1.0) / (settings.scale_prior_std * widening)
            shift_error = shift[n, d] / (settings.shift_prior_std * model.data_scale[d] * widening)
            log_prior += scale_error * scale_error + shift_error * shift_error
            # sigma_w-hat = target_noise e_d
            target_variance = model.target_variance[d] * widening * widening
            for m in range(n_basis):
                # Eq. 11: u_n^2 Psi(c_m) Sigma_n Psi(c_m)^T + sigma_w-hat^2; Eq. 9: u_n Psi(c_m) mu_n + v_n
                variance = scale[n, d] ** 2 * model.center_variances[n, d, m] + target_variance
                misfit = target_values[n, d, m] - (scale[n, d] * model.center_means[n, d, m] + shift[n, d])
                log_posterior[n, m] += misfit * misfit / variance + np.log(variance)
        log_posterior[n] = -0.5 * log_posterior[n] - 0.5 * log_prior + time_prior[n]
    # Column j of each primitive: its j-th most recently reached center (every center, in order, before the
    # first; the centers are sorted)
    n_summed = np.empty(n_prims, dtype=np.int64)
    n_past = np.empty(n_prims, dtype=np.int64)
    for n in range(n_prims):
        n_past[n] = reached_centers(model.centers, phases[n])
        n_summed[n] = n_past[n] if n_past[n] > 0 else n_basis
    contributions[:] = 0.0
    column = np.empty(n_prims)
    for j in range(n_basis):
        # Eq. 10: p(X'_n | w-hat_m) = p(w-hat_m | X'_n) p(X'_n) / sum_j p(w-hat_m | X'_j) p(X'_j), over the
        # primitives with a j-th center
        top = -np.inf
        for n in range(n_prims):
            if j < n_summed[n]:
                top = max(top, log_posterior[n, lagged_center(n_past[n], j)])
        if top == -np.inf:
            continue
        norm = 0.0
        for n in range(n_prims):
            column[n] = math.exp(log_posterior[n, lagged_center(n_past[n], j)] - top) if j < n_summed[n] else 0.0
            norm += column[n]
        # Eq. 12: d_n = sum_{c_m <= t_k} b_m p(X'_n | w-hat_m), normalized over n
        # b_m e^{r |t_k - c_j|} sum_i sum_k Psi_i(t_k) = sum_k Psi_m(t_k) e^{-r |c_m - c_j|}, c_j the nearest
        # center summed over
        for n in range(n_prims):
            if j < n_summed[n]:
                m = lagged_center(n_past[n], j)
                contributions[n] += (column[n] / norm * state.confidence_sum[n, m]
                                     * model.center_approach[max(n_past[n] - 1, 0), m])
    contributions /= contributions.sum()


@compiled_twin
def lagged_center(n_past, lag):
    """The center of a primitive that has reached ``n_past`` centers at ``lag`` (0: the nearest reached)."""
    return n_past - 1 - lag if n_past > 0 else lag


@compiled_twin
def reached_centers(centers, phase):
    """How many of the sorted ``centers`` are at or before ``phase``."""
    n_past = 0
    while n_past < centers.size and centers[n_past] <= phase:
        n_past += 1
    return n_past
