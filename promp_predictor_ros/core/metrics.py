"""Prediction errors (Sec. IV-A, Eq. 16), the novelty metrics of Table I, and how well the band is calibrated.

The band metrics score the predicted marginals N(mean, variance) of every DoF
over the unobserved remainder: coverage of the ±k sigma band, its mean
half-width (sharpness), and two proper scoring rules, the Gaussian CRPS and the
negative log-likelihood, so that no band can score well by being wide everywhere.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtr, ndtri

from .basis import RBFBasis
from .predictors import Prediction
from .promp import ProMP

#: Half-widths, in standard deviations, at which coverage is reported.
COVERAGE_SIGMAS = (1, 2, 3)
#: Half-width of the band whose mean width is reported as its sharpness (``band_sigma``'s default).
HALF_WIDTH_SIGMA = 2.0
#: Nominal coverages at which the reliability diagram reads the observed coverage.
RELIABILITY_LEVELS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99)


def nominal_coverage(sigmas) -> np.ndarray:
    """Probability that a Gaussian value lies within ±k standard deviations of its mean, per k."""
    return 2.0 * ndtr(np.asarray(sigmas, dtype=float)) - 1.0


def band_sigmas(levels) -> np.ndarray:
    """Half-width k, in standard deviations, of the band that holds a Gaussian value with probability ``level``."""
    return ndtri(0.5 + 0.5 * np.asarray(levels, dtype=float))


def _as_2d(truth) -> np.ndarray:
    x = np.asarray(truth, dtype=float)
    return x[:, None] if x.ndim == 1 else x


def remainder(prediction: Prediction, phase, truth):
    """(truth, mean, variance), each (T', D), over the samples after the prediction's observed phase.

    Parameters
    ----------
    prediction : Prediction
    phase : array_like, shape (T,)
        Phases of the true samples.
    truth : array_like, shape (T,) or (T, D)
    """
    phase = np.asarray(phase, dtype=float)
    truth = _as_2d(truth)
    if truth.shape[0] != phase.shape[0]:
        raise ValueError(f"{phase.shape[0]} phases for {truth.shape[0]} samples")
    later = phase > prediction.observed_phase
    if not np.any(later):
        raise ValueError(f"nothing left to predict after phase {prediction.observed_phase:.3g}")
    mean, variance = prediction.evaluate(phase[later])
    return truth[later], mean, variance


def mean_distance_of(mean, truth) -> float:
    """Mean Euclidean distance (over the DoFs) between predicted means and truth, arrays (T, D)."""
    return float(np.mean(np.linalg.norm(_as_2d(truth) - mean, axis=1)))


def mahalanobis_of(mean, variance, truth) -> float:
    """Eq. 16 as a mean over samples of predicted marginals (T, D), the DoFs independent."""
    return float(np.mean(np.sqrt(np.sum((_as_2d(truth) - mean) ** 2 / variance, axis=1))))


def mean_distance(prediction: Prediction, phase, truth) -> float:
    """Mean Euclidean distance between predicted mean and truth over the unobserved remainder.

    Parameters
    ----------
    prediction : Prediction
        Made with the movement observed up to ``prediction.observed_phase``.
    phase : array_like, shape (T,)
        Phases of the true samples.
    truth : array_like, shape (T,) or (T, D)
        The true movement; only samples after the observed phase count.
    """
    truth, mean, _ = remainder(prediction, phase, truth)
    return mean_distance_of(mean, truth)


def mahalanobis_error(prediction: Prediction, phase, truth) -> float:
    """Eq. 16: mean Mahalanobis distance over the remainder (the integral as a mean of samples).

    Sigma_t = Psi_t Sigma_f Psi_t^T + Sigma_o per DoF; DoFs are taken as
    independent (diagonal Sigma_t), as the predictions report marginals.
    """
    truth, mean, variance = remainder(prediction, phase, truth)
    return mahalanobis_of(mean, variance, truth)


# ------------------------------------------------------------------ the band
def gaussian_crps(mean, variance, truth) -> np.ndarray:
    """Continuous ranked probability score of N(mean, variance) for ``truth``, elementwise (closed form).

    CRPS(N(mu, s^2), y) = s (z (2 Phi(z) - 1) + 2 phi(z) - 1 / sqrt(pi)) with z = (y - mu) / s:
    the integral over x of (F(x) - 1{y <= x})^2, in the units of the data; lower is better.
    """
    std = np.sqrt(np.asarray(variance, dtype=float))
    z = (np.asarray(truth, dtype=float) - mean) / std
    density = np.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)
    return std * (z * (2.0 * ndtr(z) - 1.0) + 2.0 * density - 1.0 / math.sqrt(math.pi))


def gaussian_nll(mean, variance, truth) -> np.ndarray:
    """Negative log-likelihood of ``truth`` under N(mean, variance), elementwise, in nats."""
    variance = np.asarray(variance, dtype=float)
    return 0.5 * (np.log(2.0 * math.pi * variance) + (np.asarray(truth, dtype=float) - mean) ** 2 / variance)


def band_scores_of(mean, variance, truth) -> dict:
    """The band metrics of predicted marginals against the truth, arrays of shape (T, D).

    Returns
    -------
    dict
        ``coverage``: {k: fraction of the (t, d) within ±k sd} for k in
        :data:`COVERAGE_SIGMAS`; ``coverage_per_dof``: {k: [fraction per DoF]};
        ``half_width``: mean ±:data:`HALF_WIDTH_SIGMA` sd half-width over the
        remainder and the DoFs (data units), ``half_width_per_dof``; ``crps``
        and ``nll``: their means over (t, d), ``crps_per_dof``; ``reliability``:
        the observed coverage of the band of each nominal coverage in
        :data:`RELIABILITY_LEVELS`. Keys of the coverage maps are strings
        (``"2"``), as in the JSON outputs.
    """
    truth = _as_2d(truth)
    std = np.sqrt(variance)
    standardized = np.abs(truth - mean) / std
    coverage_per_dof = {str(k): np.mean(standardized <= k, axis=0) for k in COVERAGE_SIGMAS}
    crps = gaussian_crps(mean, variance, truth)
    half_width = HALF_WIDTH_SIGMA * std.mean(axis=0)
    return {
        "coverage": {k: float(v.mean()) for k, v in coverage_per_dof.items()},
        "coverage_per_dof": {k: v.tolist() for k, v in coverage_per_dof.items()},
        "half_width": float(half_width.mean()),
        "half_width_per_dof": half_width.tolist(),
        "crps": float(crps.mean()),
        "crps_per_dof": crps.mean(axis=0).tolist(),
        "nll": float(gaussian_nll(mean, variance, truth).mean()),
        "reliability": [float(np.mean(standardized <= k)) for k in band_sigmas(RELIABILITY_LEVELS)],
    }


def band_scores(prediction: Prediction, phase, truth) -> dict:
    """:func:`band_scores_of` over the unobserved remainder of ``prediction`` (arguments as :func:`mean_distance`)."""
    truth, mean, variance = remainder(prediction, phase, truth)
    return band_scores_of(mean, variance, truth)


def standardized_errors(prediction: Prediction, phase, truth) -> np.ndarray:
    """|truth - mean| / sd over the remainder, shape (T', D): what a reliability diagram is made of."""
    truth, mean, variance = remainder(prediction, phase, truth)
    return np.abs(truth - mean) / np.sqrt(variance)


def novelty(primitive: ProMP, basis: RBFBasis, phase, truth, observation_variance) -> dict:
    """Table I: how far a whole trajectory is from a primitive.

    Returns
    -------
    dict
        ``n_d``: (mean, std) over the movement of |x(z) - E[X_n(z)]| (Euclidean
        norm over DoFs); ``n_m``: (mean, std) of the Mahalanobis distance with
        Sigma = Psi Sigma_w Psi^T + Sigma_o (Eq. 16 at t_k = 0).
    """
    truth = _as_2d(truth)
    mean, variance = primitive.trajectory(basis, phase)
    variance = variance + np.asarray(observation_variance, dtype=float)
    distance = np.linalg.norm(truth - mean, axis=1)
    mahalanobis = np.sqrt(np.sum((truth - mean) ** 2 / variance, axis=1))
    return {"n_d": (float(distance.mean()), float(distance.std())),
            "n_m": (float(mahalanobis.mean()), float(mahalanobis.std()))}
