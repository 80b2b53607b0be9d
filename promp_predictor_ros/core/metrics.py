"""Prediction errors (Sec. IV-A, Eq. 16) and the novelty metrics of Table I."""

from __future__ import annotations

import numpy as np

from .basis import RBFBasis
from .predictors import Prediction
from .promp import ProMP


def _as_2d(truth) -> np.ndarray:
    x = np.asarray(truth, dtype=float)
    return x[:, None] if x.ndim == 1 else x


def _remainder(prediction: Prediction, phase, truth):
    phase = np.asarray(phase, dtype=float)
    truth = _as_2d(truth)
    if truth.shape[0] != phase.shape[0]:
        raise ValueError(f"{phase.shape[0]} phases for {truth.shape[0]} samples")
    later = phase > prediction.observed_phase
    if not np.any(later):
        raise ValueError(f"nothing left to predict after phase {prediction.observed_phase:.3g}")
    mean, variance = prediction.evaluate(phase[later])
    return truth[later], mean, variance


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
    truth, mean, _ = _remainder(prediction, phase, truth)
    return float(np.mean(np.linalg.norm(truth - mean, axis=1)))


def mahalanobis_error(prediction: Prediction, phase, truth) -> float:
    """Eq. 16: mean Mahalanobis distance over the remainder (the integral as a mean of samples).

    Sigma_t = Psi_t Sigma_f Psi_t^T + Sigma_o per DoF; DoFs are taken as
    independent (diagonal Sigma_t), as the predictions report marginals.
    """
    truth, mean, variance = _remainder(prediction, phase, truth)
    return float(np.mean(np.sqrt(np.sum((truth - mean) ** 2 / variance, axis=1))))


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
