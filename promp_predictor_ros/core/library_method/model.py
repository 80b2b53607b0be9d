"""The records every step of the library method takes: model, settings, state and output.

* :class:`LibraryModel`: the arrays made once per library and parameter set
  (primitive moments at the centers, basis rows, noise variances);
* :class:`LibrarySettings`: the scalar settings, one field per parameter of
  the library method's table (:data:`~..parameters.PARAMETERS`) plus the
  constants of the update;
* :class:`LibraryState`: what one movement carries from sample to sample
  (the RLS matrix, the target weights, the fit statistics);
* :class:`LibraryOutput`: what one update writes (u, v, d, the predicted
  weights and the horizon).

They are named tuples of arrays and floats so that the numpy steps and their
numba twins take the same records.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from ..library import ProMPLibrary
from ..parameters import PARAMETERS, PHASE_UNIT, Method

#: Bound on the mean diagonal of the RLS matrix P of Eq. 5 (P_0 = I) that forgetting never takes it past.
RLS_MAX_TRACE = 1e6
#: Cap on r2 (t_k - c_m) in Eq. 15: a via-point e^40 times noisier than r1 carries no information,
#: and the cap keeps large ``noise_growth`` from overflowing.
MAX_NOISE_EXPONENT = 40.0

LibraryModel = namedtuple("LibraryModel", (
    "centers",               # c_m, (M,)
    "center_basis",          # row m is Psi(c_m), (M, M)
    "means",                 # mu_n per DoF, (N, D, M)
    "mean_moments",          # mu_n^2 and mu_n, (2, N, D, M)
    "means_by_dof",          # mu_n, (D, N, M)
    "blocks",                # per-DoF blocks of Sigma_n, (N, D, M, M)
    "center_means",          # Psi(c_m) mu_n, (N, D, M)
    "center_variances",      # Psi(c_m) Sigma_n Psi(c_m)^T, (N, D, M)
    "center_cross",          # Psi_c Sigma_n, (N, D, M, M)
    "center_gram",           # Psi_c Sigma_n Psi_c^T, (N, D, M, M)
    "horizon_basis",         # Psi on the horizon grid, (T, M)
    "horizon_pairs",         # Psi_m Psi_k on the horizon, m <= k, (T, M (M + 1) / 2)
    "center_approach",       # e^{-r |c_j - c_m|}, row j: the approach coefficients of Eq. 12 relative to c_j, (M, M)
    "data_scale",            # each DoF's range in the library, (D,)
    "noise_base_variance",   # r1 of Eq. 15, (D,)
    "target_variance",       # sigma_w-hat^2 of Eq. 11, (D,)
    "observation_variance",  # Sigma_y of Eq. 15 and of the horizon, (D,)
    "center_inverse",        # Psi_c^-1: weights from values at the centers, (M, M)
    "fit_prior",             # information of Eq. 8's prior, not forgotten: P_u on log u_n, P_v on v_n, (N, D, 2)
))

#: The library method's parameters: the first fields of :class:`LibrarySettings`.
PARAMETER_SETTINGS = tuple(spec.name for spec in PARAMETERS[Method.LIBRARY])
LibrarySettings = namedtuple("LibrarySettings", PARAMETER_SETTINGS + (
    "basis_variance", "phase_unit", "rls_max_trace", "max_noise_exponent"))

LibraryState = namedtuple("LibraryState", (
    "rls_covariance",   # P of Eq. 5 per primitive (on its own time axis), (N, M, M)
    "target_weights",   # w-hat of Eq. 5 per primitive, (N, D, M)
    "confidence_sum",   # numerator of Eq. 6 per primitive, (N, M)
    "fit_information",  # R of the (u, v) fit in information form R theta = q, (N, D, 2, 2)
    "fit_vector",       # q, (N, D, 2)
))

LibraryOutput = namedtuple("LibraryOutput", (
    "scale",              # u_n per DoF, (N, D)
    "shift",              # v_n per DoF, (N, D)
    "contributions",      # d_n, (N,)
    "weight_mean",        # (D, M)
    "weight_covariance",  # per-DoF blocks, (D, M, M)
    "horizon_mean",       # (T, D)
    "horizon_variance",   # (T, D)
    "phase",              # the blend's phase of the sample, (1,)
))


class LibraryArrays:
    """What a library contributes to :class:`LibraryModel`, computed once per library."""

    def __init__(self, library: ProMPLibrary):
        basis = library.basis
        self.basis = basis
        self.data_scale = library.data_scale()
        means = library.stacked_means()                            # (N, D, M)
        blocks = library.stacked_block_covariances()               # (N, D, M, M)
        center_basis = basis(basis.centers)
        cross = np.ascontiguousarray(center_basis @ blocks)
        self.scale_spread = demonstration_scale_spread(means, blocks)
        self.fields = dict(
            centers=basis.centers,
            center_basis=center_basis,
            means=means,
            mean_moments=np.stack([means ** 2, means]),
            means_by_dof=np.ascontiguousarray(means.transpose(1, 0, 2)),
            blocks=blocks,
            center_means=np.einsum("km,ndm->ndk", center_basis, means),
            center_variances=np.einsum("km,ndml,kl->ndk", center_basis, blocks, center_basis),
            center_cross=cross,
            center_gram=np.ascontiguousarray(cross @ center_basis.T),
            center_inverse=np.linalg.inv(center_basis),
        )

    def model(self, params, horizon_basis, observation_variance) -> LibraryModel:
        """The model for the validated library-method ``params``, the horizon's basis rows and Sigma_y (D,)."""
        scale = self.data_scale
        basis = self.basis
        return LibraryModel(
            **self.fields,
            horizon_basis=horizon_basis,
            horizon_pairs=basis_pair_products(horizon_basis),
            center_approach=np.exp(-params["approach_decay"] * np.abs(basis.centers[:, None] - basis.centers)),
            data_scale=scale,
            noise_base_variance=(params["noise_base"] * scale) ** 2,
            target_variance=(params["target_noise"] * scale) ** 2,
            observation_variance=observation_variance,
            fit_prior=self.fit_prior(params),
        )

    def fit_prior(self, params) -> np.ndarray:
        """The information of Eq. 8's prior on (log u_n, v_n), (N, D, 2).

        log u_n ~ N(0, sigma_u^2) and v_n ~ N(0, (sigma_v range)^2), each worth
        ``fit_prior_weight`` pseudo-observations: P_u = weight range^2 / sigma_u^2,
        P_v = weight / sigma_v^2, so that one standard deviation of either costs
        as much as ``fit_prior_weight`` units of phase of data rows a range off.
        sigma_u^2 = ``fit_scale_prior_std``^2 + the spread of the primitive's own
        demonstrations in scale (:func:`demonstration_scale_spread`) squared.
        """
        weight = params["fit_prior_weight"]
        n_prims, n_dofs = self.fields["means"].shape[:2]
        prior = np.empty((n_prims, n_dofs, 2))
        scale_variance = params["fit_scale_prior_std"] ** 2 + self.scale_spread ** 2
        prior[..., 0] = weight * self.data_scale ** 2 / scale_variance
        prior[..., 1] = weight / params["fit_shift_prior_std"] ** 2
        return prior

    def settings(self, params) -> LibrarySettings:
        """The scalar settings for the validated library-method ``params``."""
        return LibrarySettings(**{name: float(params[name]) for name in PARAMETER_SETTINGS},
                               basis_variance=self.basis.variance, phase_unit=PHASE_UNIT,
                               rls_max_trace=RLS_MAX_TRACE, max_noise_exponent=MAX_NOISE_EXPONENT)

    def new_state(self) -> LibraryState:
        """The state before a movement's first sample: P_0 = I, w_0 = 0 and no fit rows.

        The fit's prior is not part of the state: it is added when (u, v) is solved
        (``LibraryModel.fit_prior``), so that forgetting never wears it away.
        """
        n_prims, n_dofs, n_basis = self.fields["means"].shape
        return LibraryState(rls_covariance=np.tile(np.eye(n_basis), (n_prims, 1, 1)),
                            target_weights=np.zeros((n_prims, n_dofs, n_basis)),
                            confidence_sum=np.zeros((n_prims, n_basis)),
                            fit_information=np.zeros((n_prims, n_dofs, 2, 2)),
                            fit_vector=np.zeros((n_prims, n_dofs, 2)))

    def new_output(self, horizon: int) -> LibraryOutput:
        """Uninitialized output arrays for one update."""
        n_prims, n_dofs, n_basis = self.fields["means"].shape
        return LibraryOutput(scale=np.empty((n_prims, n_dofs)), shift=np.empty((n_prims, n_dofs)),
                             contributions=np.empty(n_prims), weight_mean=np.empty((n_dofs, n_basis)),
                             weight_covariance=np.empty((n_dofs, n_basis, n_basis)),
                             horizon_mean=np.empty((horizon, n_dofs)), horizon_variance=np.empty((horizon, n_dofs)),
                             phase=np.empty(1))



def demonstration_scale_spread(means, blocks):
    """Standard deviation of the demonstrations' scale about each primitive's mean, per DoF, (N, D).

    A demonstration's weights w ~ N(mu, Sigma) (per DoF) have the least-squares scale
    u = c^T (w - mean(w)) / c^T c on the centered mean c = mu - mean(mu), of variance
    c^T Sigma c / (c^T c)^2 (0 for a constant mean, whose scale nothing tells, and where Sigma is not
    positive semi-definite along c).
    """
    centered = means - means.mean(axis=-1, keepdims=True)
    norm = np.einsum("ndm,ndm->nd", centered, centered)
    variance = np.maximum(np.einsum("ndm,ndmk,ndk->nd", centered, blocks, centered), 0.0)
    informative = norm > 1e-12 * (1.0 + np.einsum("ndm,ndm->nd", means, means))
    return np.sqrt(np.where(informative, variance / np.where(informative, norm, 1.0) ** 2, 0.0))


def basis_pair_products(horizon_basis):
    """Products Psi_m(z_t) Psi_k(z_t) of every basis pair m <= k on the horizon, shape (T, M (M + 1) / 2).

    The pair (m, k), m < k, counts twice, so that its product with the packed
    upper triangle of a symmetric Sigma is diag(Psi Sigma Psi^T).
    """
    upper_m, upper_k = np.triu_indices(horizon_basis.shape[1])
    pairs = horizon_basis[:, upper_m] * horizon_basis[:, upper_k]
    pairs[:, upper_m != upper_k] *= 2.0
    return np.ascontiguousarray(pairs)
