"""Online trajectory predictors: the paper's library method and the Dermy et al. baseline.

Both take one observation at a time, ``update(phase, y)``, and return a
:class:`Prediction` of the whole movement on a fixed phase grid (the horizon).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from .basis import RBFBasis
from .library import ProMPLibrary
from .parameters import PARAMETERS, PHASE_UNIT, Method, validate_parameters

#: Bound on the mean diagonal of the RLS matrix P of Eq. 5 (P_0 = I) that forgetting never takes it past.
RLS_MAX_TRACE = 1e6
#: Cap on r2 (t_k - c_m) in Eq. 15: a via-point e^40 times noisier than r1 carries no information,
#: and the cap keeps large ``noise_growth`` from overflowing.
MAX_NOISE_EXPONENT = 40.0


@dataclass
class Prediction:
    """The predicted distribution of the movement after one observation.

    Attributes
    ----------
    phase : ndarray, shape (T,)
        The horizon grid over [0, 1].
    mean, variance : ndarray, shape (T, D)
        Predicted mean and marginal variance of the observed value (the weight
        uncertainty plus the observation noise, as Sigma_t of Eq. 16).
    observed_phase : float
        Phase of the last observation, t_k.
    n_observations : int
        Observations of this movement so far.
    primitive_names : tuple of str
    contributions : ndarray, shape (N,)
        d_n of Eq. 12 (library method); one-hot on the chosen primitive (baseline).
    scale, shift : ndarray, shape (N, D)
        u_n and v_n of Eq. 8 per DoF (library method); ones and zeros (baseline).
    chosen : int or None
        Index of the primitive the baseline conditioned; None for the library method.
    weight_mean : ndarray, shape (D, M)
        Mean of the predicted weights.
    weight_covariance : ndarray, shape (D, M, M)
        Per-DoF blocks of the predicted weight covariance.
    observation_variance : ndarray, shape (D,)
        Observation noise variance per DoF, included in ``variance``.
    basis : RBFBasis
    """

    phase: np.ndarray
    mean: np.ndarray
    variance: np.ndarray
    observed_phase: float
    n_observations: int
    primitive_names: tuple
    contributions: np.ndarray
    scale: np.ndarray
    shift: np.ndarray
    chosen: int | None
    weight_mean: np.ndarray
    weight_covariance: np.ndarray
    observation_variance: np.ndarray
    basis: RBFBasis

    def evaluate(self, phase) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance (each (T, D)) at arbitrary phases."""
        psi = self.basis(phase)
        mean = psi @ self.weight_mean.T
        variance = np.einsum("tm,dmk,tk->td", psi, self.weight_covariance, psi)
        return mean, variance + self.observation_variance


class _OnlinePredictor:
    """What both predictors share: parameters, input checks and the horizon grid."""

    method = ""

    def __init__(self, library: ProMPLibrary, **params):
        if not isinstance(library, ProMPLibrary):
            raise TypeError(f"library must be a ProMPLibrary, got {type(library).__name__}")
        self.library = library
        self.basis = library.basis
        self.params = validate_parameters(self.method, params)
        self._scale = library.data_scale()
        self._means = library.stacked_means()                      # (N, D, M)
        self._apply_parameters()
        self.reset()

    @property
    def n_dofs(self) -> int:
        return self.library.n_dofs

    def configure(self, **params) -> None:
        """Change parameters; all are checked first, and none changes if one is invalid.

        The movement under way goes on with the new values.
        """
        self.params = validate_parameters(self.method, params, self.params)
        self._apply_parameters()

    def _apply_parameters(self) -> None:
        self.horizon_phase = np.linspace(0.0, 1.0, self.params["horizon"])
        self._horizon_basis = self.basis(self.horizon_phase)      # (T, M)
        self._observation_variance = (self.params["observation_noise"] * self._scale) ** 2

    def _check_sample(self, phase, y) -> tuple[float, np.ndarray]:
        try:
            phase = float(phase)
        except (TypeError, ValueError):
            raise ValueError(f"phase must be a number, got {phase!r}") from None
        if not math.isfinite(phase):
            raise ValueError(f"phase must be finite, got {phase}")
        y = np.asarray(y, dtype=float).reshape(-1)
        if y.shape != (self.n_dofs,):
            raise ValueError(f"observation has {y.size} values, the library has {self.n_dofs} DoFs "
                             f"({', '.join(self.library.dof_names)})")
        if not np.isfinite(y).all():
            raise ValueError(f"observation contains NaN or Inf: {y.tolist()}")
        if self.last_phase is not None and phase < self.last_phase:
            raise ValueError(f"phase went backwards: {phase:.6g} after {self.last_phase:.6g} "
                             "(call reset() to start a new movement)")
        return phase, y

    def _horizon(self, weight_mean, weight_blocks) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance (each (T, D)) on the horizon grid of the weight distribution."""
        psi = self._horizon_basis
        variance = np.einsum("dtm,tm->td", psi @ weight_blocks, psi)          # diag(Psi Sigma_d Psi^T)
        return psi @ weight_mean.T, np.maximum(variance, 0.0) + self._observation_variance

    def _prediction(self, mean, variance, weight_mean, weight_blocks, contributions, scale, shift,
                    chosen) -> Prediction:
        return Prediction(
            phase=self.horizon_phase, mean=mean, variance=variance,
            observed_phase=self.last_phase, n_observations=self.n_observations,
            primitive_names=self.library.names, contributions=contributions,
            scale=scale, shift=shift, chosen=chosen, weight_mean=weight_mean,
            weight_covariance=weight_blocks, observation_variance=self._observation_variance,
            basis=self.basis)


class LibraryPredictor(_OnlinePredictor):
    """The paper's method (Oikonomou et al. 2024, Sec. III B-F).

    After each observation: RLS with forgetting updates the observed
    trajectory's weights (Eq. 5); confidence and approach coefficients weigh
    them (Eqs. 6-7); every primitive is fitted by a scale and a shift per DoF
    with a recursive least squares (Eqs. 8-9); Bayes' rule gives each fitted
    primitive's contribution (Eqs. 10-12); the blend (Eqs. 13-14) is
    conditioned on the recent target values and on the last observation (Eq. 15).

    Choices where the paper is silent:

    * forgetting is per 1 % of phase (``PHASE_UNIT``), and each step's fit rows
      are weighted by the phase they cover, so the result does not depend on the
      sample rate; the fit starts from u = 1, v = 0 with unit prior information;
    * Eqs. 11 and 15 use the observed trajectory's value at c_m, Psi(c_m) w-hat
      (what w-hat_m stands for in the normalized basis);
    * for D > 1 every DoF has its own target weights and (u, v); the evidence
      for a primitive at center m is the product over DoFs of the per-DoF
      likelihoods (their log-likelihoods add), so one set of contributions d_n
      blends all DoFs; the blend and the conditioning use each DoF's block of
      Sigma_w (every DoF is observed at every sample);
    * noise parameters are fractions of each DoF's range in the library
      (:meth:`ProMPLibrary.data_scale`), and the scale-penalty row of Eq. 8 is
      multiplied by that range, so one set of defaults serves radians and millimetres.

    Changes to the method as printed (each measured in the README; the paper's
    version is ``scale_penalty_target=0``, ``scale_prior_std`` and
    ``shift_prior_std`` at their upper bound, which make the prior uniform):

    * the soft constraint of Eq. 8 pulls u_n toward ``scale_penalty_target``
      (default 1, "not scaled") rather than toward 0;
    * Eq. 10's prior p(X'_n) is a Gaussian on (u_n - 1, v_n) instead of
      uniform, so a primitive that needs less transforming is preferred;
    * Eq. 12 sums the evidence of the centers already reached (c_m <= t_k).
    """

    method = "library"

    def __init__(self, library: ProMPLibrary, kernel: str | None = None, **params):
        self.kernel = resolve_kernel(kernel)
        basis = library.basis
        self._centers = basis.centers
        self._center_basis = basis(basis.centers)                  # (M, M), row m = Psi(c_m)
        blocks = library.stacked_block_covariances()
        self._blocks = blocks                                      # (N, D, M, M)
        # Primitive mean and variance at every center, (N, D, M).
        means = library.stacked_means()
        self._center_means = np.einsum("km,ndm->ndk", self._center_basis, means)
        self._center_variances = np.einsum("km,ndml,kl->ndk", self._center_basis, blocks,
                                           self._center_basis)
        self._mean_moments = np.stack([means ** 2, means])         # mu^2 and mu, (2, N, D, M)
        self._means_by_dof = np.ascontiguousarray(means.transpose(1, 0, 2))          # (D, N, M)
        if self.kernel == "compiled":
            self._compiled = _compiled_module()
            self._center_cross, self._center_gram = self._compiled.center_products(self._center_basis, blocks)
        super().__init__(library, **params)
        if self.kernel == "compiled":                            # compile, or load from numba's cache, now
            self._compiled_update(0.0, 0.0, np.zeros(self.n_dofs))
            self.reset()

    def _apply_parameters(self) -> None:
        super()._apply_parameters()
        p = self.params
        self._noise_base_variance = (p["noise_base"] * self._scale) ** 2             # r1 per DoF
        self._target_variance = (p["target_noise"] * self._scale) ** 2
        if self.kernel == "compiled":
            self._horizon_pairs = self._compiled.basis_pair_products(self._horizon_basis)
            self._settings = self._compiled.settings_vector(p, self.basis.variance, PHASE_UNIT, RLS_MAX_TRACE,
                                                            MAX_NOISE_EXPONENT)

    def reset(self) -> None:
        """Forget the movement so far: the next update starts a new one."""
        n_prims, n_dofs, n_basis = self._means.shape
        self.last_phase = None
        self.n_observations = 0
        self._rls_covariance = np.eye(n_basis)                      # P, Eq. 5 (P_0 = I)
        self._target_weights = np.zeros((n_dofs, n_basis))         # w-hat, Eq. 5 (w_0 = 0)
        self._confidence_sum = np.zeros(n_basis)                    # numerator of Eq. 6
        # Information form of the (u, v) RLS: R theta = q, prior theta_0 = (1, 0) with information
        # diag(range^2, 1), so that the prior weighs a unit of scale like a range of shift.
        self._fit_information = np.zeros((n_prims, n_dofs, 2, 2))
        self._fit_information[..., 0, 0] = self._scale ** 2
        self._fit_information[..., 1, 1] = 1.0
        self._fit_vector = np.zeros((n_prims, n_dofs, 2))
        self._fit_vector[..., 0] = self._scale ** 2

    @property
    def target_weights(self) -> np.ndarray:
        """The online estimate w-hat of the observed trajectory's weights (Eq. 5), shape (D, M)."""
        return self._target_weights.copy()

    def update(self, phase, y) -> Prediction:
        """Feed one observation ``y`` (D,) at ``phase`` and return the new prediction."""
        phase, y = self._check_sample(phase, y)
        step = 0.0 if self.last_phase is None else phase - self.last_phase
        self.last_phase = phase
        self.n_observations += 1
        if self.kernel == "compiled":
            return self._compiled_update(phase, step, y)
        return self._numpy_update(phase, step, y)

    def _compiled_update(self, phase, step, y) -> Prediction:
        n_prims, n_dofs, n_basis = self._means.shape
        horizon = len(self.horizon_phase)
        scale, shift = np.empty((n_prims, n_dofs)), np.empty((n_prims, n_dofs))
        contributions = np.empty(n_prims)
        weight_mean, weight_blocks = np.empty((n_dofs, n_basis)), np.empty((n_dofs, n_basis, n_basis))
        mean, variance = np.empty((horizon, n_dofs)), np.empty((horizon, n_dofs))
        self._compiled.library_step(
            phase, step, y, self._settings, self._centers, self._center_basis, self._means, self._blocks,
            self._center_means, self._center_variances, self._center_cross, self._center_gram,
            self._horizon_basis, self._horizon_pairs, self._scale, self._noise_base_variance,
            self._target_variance, self._observation_variance,
            self._rls_covariance, self._target_weights, self._confidence_sum, self._fit_information,
            self._fit_vector,
            scale, shift, contributions, weight_mean, weight_blocks, mean, variance)
        return self._prediction(mean, variance, weight_mean, weight_blocks, contributions, scale, shift, None)

    def _numpy_update(self, phase, step, y) -> Prediction:
        p = self.params
        psi = self.basis(phase)[0]                                  # (M,)

        # Eq. 5: RLS with forgetting for the target weights (one P for all DoFs). Forgetting is
        # limited so that trace(P) stays within RLS_MAX_TRACE * M (trace(P - g p^T) <= trace(P)):
        # P cannot wind up in the directions of basis functions the movement has not reached yet,
        # nor explode after a long gap between samples.
        forgetting = min(1.0, max(p["forgetting_factor"] ** (step / PHASE_UNIT),
                                  self._rls_covariance.trace() / (RLS_MAX_TRACE * len(psi))))
        p_psi = self._rls_covariance @ psi
        gain = p_psi / (forgetting + psi @ p_psi)
        updated = self._rls_covariance - np.outer(gain, p_psi)
        self._rls_covariance = (0.5 / forgetting) * (updated + updated.T)          # kept exactly symmetric
        residual = y - self._target_weights @ psi
        self._target_weights += residual[:, None] * gain            # P_k Psi^T equals the gain
        target_weights = self._target_weights                       # (D, M)

        # Eq. 6: confidence; Eq. 7: approach, decaying on both sides of t_k.
        self._confidence_sum += psi
        confidence = self._confidence_sum / self._confidence_sum.sum()
        approach = confidence * np.exp(-p["approach_decay"] * np.abs(phase - self._centers))

        # Eq. 8: rows b_m (u mu_m + v - w-hat_m), h1 (u E[X_n(t_k)] + v - o), h2 (u - scale_penalty_target),
        # accumulated with forgetting into the normal equations of every (n, d).
        means = self._means                                         # (N, D, M)
        expected_now = means @ psi                                  # E[X_n(t_k)], (N, D)
        b2 = approach ** 2
        # h2 is made unit-free by the DoF's range: a unit of scale costs as much as a range of value.
        h1, h2 = p["continuity_weight"] ** 2, (p["scale_penalty"] * self._scale) ** 2
        squares, sums = self._mean_moments @ b2                    # sum_m b_m^2 mu_m^2, sum_m b_m^2 mu_m, (N, D)
        products = (self._means_by_dof @ (b2 * target_weights)[..., None])[..., 0].T   # sum_m b_m^2 mu_m w-hat_m
        continuity = h1 * expected_now
        gram = np.empty_like(self._fit_information)
        gram[..., 0, 0] = squares + continuity * expected_now + h2
        gram[..., 0, 1] = gram[..., 1, 0] = sums + continuity
        gram[..., 1, 1] = b2.sum() + h1
        rhs = np.empty_like(self._fit_vector)
        rhs[..., 0] = products + continuity * y + h2 * p["scale_penalty_target"]
        rhs[..., 1] = target_weights @ b2 + h1 * y
        fit_forgetting = p["fit_forgetting_factor"] ** (step / PHASE_UNIT)
        weight = step / PHASE_UNIT
        self._fit_information = fit_forgetting * self._fit_information + weight * gram
        self._fit_vector = fit_forgetting * self._fit_vector + weight * rhs
        scale, shift = _solve_2x2(self._fit_information, self._fit_vector)   # (N, D) each

        # Eq. 9 at the centers; Eqs. 10-11: likelihood of the target values there.
        target_values = target_weights @ self._center_basis.T       # Psi(c_m) w-hat, (D, M)
        fitted_mean = scale[..., None] * self._center_means + shift[..., None]
        fitted_variance = scale[..., None] ** 2 * self._center_variances + self._target_variance[:, None]
        # The log-likelihood up to its constant -D M log(2 pi) / 2, which the normalization over n removes.
        misfit = target_values - fitted_mean
        misfit *= misfit
        misfit /= fitted_variance
        misfit += np.log(fitted_variance)
        log_likelihood = -0.5 * misfit.sum(axis=1)
        # Eq. 10 with the prior p(X'_n): Gaussian in (u_n - 1) and v_n over the DoFs.
        log_prior = -0.5 * (((scale - 1.0) / p["scale_prior_std"]) ** 2
                            + (shift / (p["shift_prior_std"] * self._scale)) ** 2).sum(axis=1)
        log_posterior = log_likelihood + log_prior[:, None]
        log_posterior -= log_posterior.max(axis=0, keepdims=True)
        posterior = np.exp(log_posterior)
        posterior /= posterior.sum(axis=0, keepdims=True)          # (N, M)

        # Eq. 12: contributions, with the evidence of the centers already reached only: ahead of
        # t_k, w-hat is the RLS extrapolation towards w_0 = 0, not an observation.
        past = self._centers <= phase
        contributions = posterior @ (approach * past if past.any() else approach)
        contributions /= contributions.sum()

        blend_mean, blend_cov = blend(contributions, scale, shift, means, self._blocks)

        # Eq. 15: condition on the past target values at c_m <= t_k (noise r1 e^{r2 (t_k - c_m)})
        # and on the last observation.
        rows = np.vstack([self._center_basis[past], psi[None, :]])               # (K, M)
        noise = np.empty((self.n_dofs, len(rows)))
        growth = np.minimum(p["noise_growth"] * (phase - self._centers[past]), MAX_NOISE_EXPONENT)
        noise[:, :-1] = self._noise_base_variance[:, None] * np.exp(growth)[None, :]
        noise[:, -1] = self._observation_variance
        values = np.concatenate([target_values[:, past], y[:, None]], axis=1)
        weight_mean, weight_blocks = condition(blend_mean, blend_cov, rows, values, noise)
        return self._prediction(*self._horizon(weight_mean, weight_blocks), weight_mean, weight_blocks,
                                contributions, scale, shift, None)


class BaselinePredictor(_OnlinePredictor):
    """Dermy et al. 2017 as the paper's Sec. IV-A uses it.

    After every observation, from scratch: the primitive with the highest
    likelihood of all observations so far (each sample scored under the
    primitive's marginal at its phase plus observation noise, samples taken as
    independent, as Dermy et al. do), conditioned on all of them (Eq. 2) over
    the full D*M weight covariance. Eq. 2 is applied in its information form,
    the same posterior as stacking every observation as a via-point in the
    gain form, so its cost grows with the number of samples as the original's.
    """

    method = "baseline"
    #: The baseline has only its numpy code (its cost is the point of the comparison).
    kernel = "numpy"

    def __init__(self, library: ProMPLibrary, **params):
        self._precisions = np.linalg.inv(library.stacked_covariances())   # Sigma_w^-1 per primitive
        self._blocks = library.stacked_block_covariances()
        super().__init__(library, **params)

    def reset(self) -> None:
        """Forget the movement so far: the next update starts a new one."""
        self.last_phase = None
        self.n_observations = 0
        self._phases = np.empty(64)
        self._values = np.empty((64, self.n_dofs))

    def update(self, phase, y) -> Prediction:
        """Feed one observation ``y`` (D,) at ``phase`` and return the new prediction."""
        phase, y = self._check_sample(phase, y)
        k = self.n_observations
        if k == len(self._phases):
            self._phases = np.concatenate([self._phases, np.empty(k)])
            self._values = np.concatenate([self._values, np.empty((k, self.n_dofs))])
        self._phases[k], self._values[k] = phase, y
        self.last_phase = phase
        self.n_observations = k + 1
        phases, values = self._phases[:k + 1], self._values[:k + 1]
        psi = self.basis(phases)                                     # (k, M)

        # Recognition: log-likelihood of every observation under every primitive.
        mean = np.einsum("tm,ndm->ntd", psi, self._means)
        variance = np.einsum("tm,ndml,tl->ntd", psi, self._blocks, psi) + self._observation_variance
        log_likelihood = -0.5 * (np.log(2 * np.pi * variance) + (values - mean) ** 2 / variance).sum(axis=(1, 2))
        chosen = int(np.argmax(log_likelihood))

        # Eq. 2 on all observations, information form:
        # Sigma^-1 = Sigma_w^-1 + H^T Sigma_y^-1 H, mu = Sigma (Sigma_w^-1 mu_w + H^T Sigma_y^-1 y).
        n_dofs, n_basis = self._means.shape[1:]
        gram = psi.T @ psi
        precision = self._precisions[chosen].copy()
        information = self._precisions[chosen] @ self._means[chosen].reshape(-1)
        for d in range(n_dofs):
            block = slice(d * n_basis, (d + 1) * n_basis)
            precision[block, block] += gram / self._observation_variance[d]
            information[block] += psi.T @ values[:, d] / self._observation_variance[d]
        factor = np.linalg.cholesky(precision)
        covariance = _cholesky_inverse(factor)
        weight_mean = (covariance @ information).reshape(n_dofs, n_basis)
        blocks = covariance.reshape(n_dofs, n_basis, n_dofs, n_basis)[np.arange(n_dofs), :, np.arange(n_dofs), :]
        n_prims = len(self.library)
        contributions = np.zeros(n_prims)
        contributions[chosen] = 1.0
        return self._prediction(*self._horizon(weight_mean, blocks), weight_mean, blocks, contributions,
                                np.ones((n_prims, n_dofs)), np.zeros((n_prims, n_dofs)), chosen)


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
    mean = np.einsum("n,ndm->dm", contributions, scale[..., None] * means + shift[..., None])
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
    """
    cross = rows @ covariance                                      # Psi Sigma, (D, K, M)
    innovation = cross @ rows.T                                    # Psi Sigma Psi^T, (D, K, K)
    innovation.reshape(len(innovation), -1)[:, ::len(rows) + 1] += noise      # + Sigma_y on the diagonals
    # S = L L^T; with A = L^-1 Psi Sigma and a = L^-1 (y - Psi mu): mu' = mu + A^T a, Sigma' = Sigma - A^T A.
    inverse_factor = _inverse_cholesky_factors(innovation)
    whitened = inverse_factor @ cross                              # A, (D, K, M)
    residual = inverse_factor @ (values - mean @ rows.T)[..., None]        # a, (D, K, 1)
    whitened_t = np.swapaxes(whitened, 1, 2)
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


def _solve_2x2(matrix, vector):
    """Solve the stacked 2x2 systems matrix @ x = vector; returns the two components."""
    a, b, c, d = matrix[..., 0, 0], matrix[..., 0, 1], matrix[..., 1, 0], matrix[..., 1, 1]
    det = a * d - b * c
    first = (d * vector[..., 0] - b * vector[..., 1]) / det
    second = (a * vector[..., 1] - c * vector[..., 0]) / det
    return first, second


def _cholesky_inverse(factor):
    """Inverse of L L^T from its Cholesky factor L."""
    inverse_factor = np.linalg.solve(factor, np.eye(len(factor)))
    return inverse_factor.T @ inverse_factor


PREDICTORS = {Method.LIBRARY: LibraryPredictor, Method.BASELINE: BaselinePredictor}

#: How the library method's update runs: "compiled" (numba, :mod:`.compiled`), "numpy", or "auto"
#: (compiled when numba imports). ``PROMP_PREDICTOR_KERNEL`` sets the default.
KERNELS = ("auto", "compiled", "numpy")
KERNEL_VARIABLE = "PROMP_PREDICTOR_KERNEL"


def _compiled_module():
    from . import compiled

    return compiled


def resolve_kernel(kernel: str | None = None) -> str:
    """The kernel ``kernel`` (None: ``$PROMP_PREDICTOR_KERNEL``, else "auto") stands for: "compiled" or "numpy"."""
    source = "kernel"
    if kernel is None:
        kernel, source = os.environ.get(KERNEL_VARIABLE, "auto"), KERNEL_VARIABLE
    if kernel not in KERNELS:
        raise ValueError(f"{source} must be one of {', '.join(KERNELS)}, got {kernel!r}")
    if kernel == "numpy":
        return kernel
    try:
        _compiled_module()
    except ImportError as error:
        if kernel == "compiled":
            raise ValueError(f"{source}=compiled needs numba, which does not import: {error}") from None
        return "numpy"
    return "compiled"


def make_predictor(method: str, library: ProMPLibrary, kernel: str | None = None, **params):
    """Build the predictor for ``method`` ('library' or 'baseline') with ``params``.

    ``kernel`` (see :func:`resolve_kernel`) applies to the library method; the
    baseline always runs in numpy.
    """
    if method not in PREDICTORS:
        raise ValueError(f"unknown method {method!r} (use one of: {', '.join(PREDICTORS)})")
    if method == "library":
        return LibraryPredictor(library, kernel=kernel, **params)
    return PREDICTORS[method](library, **params)


def parameter_defaults(method: str) -> Mapping:
    """Default value of every parameter of ``method``."""
    return {spec.name: spec.default for spec in PARAMETERS[method]}
