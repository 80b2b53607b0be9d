"""Probabilistic Movement Primitives: training by ridge regression (Sec. II-A, Eq. 1)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .basis import RBFBasis

#: Ridge parameter gamma of Eq. 1 (weights per demonstration).
DEFAULT_RIDGE = 1e-6
#: Added to the diagonal of Sigma_w so it is positive definite with few demos,
#: relative to the mean per-weight variance of the demos' weights (absolute
#: 1e-6 when all demos are identical).
DEFAULT_COVARIANCE_REGULARIZATION = 1e-3


@dataclass
class ProMP:
    """One D-dimensional primitive: a Gaussian over M weights per DoF.

    Attributes
    ----------
    name : str
        Primitive name.
    mean : ndarray, shape (D, M)
        Weight mean mu_w, one row per DoF.
    covariance : ndarray, shape (D*M, D*M)
        Weight covariance Sigma_w over the DoF-major stacked weights
        ``mean.reshape(-1)`` (so cross-DoF correlations are kept).
    dof_names : tuple of str
        Name of each DoF.
    duration : float
        Mean demonstration duration in seconds (1.0 when demos had no time stamps).
    n_demos : int
        Number of demonstrations it was trained from.
    duration_std : float
        Standard deviation of the demonstrations' durations in seconds (the sample
        standard deviation; 0 without time stamps or with one demonstration).
    """

    name: str
    mean: np.ndarray
    covariance: np.ndarray
    dof_names: tuple
    duration: float
    n_demos: int
    duration_std: float = 0.0

    @property
    def n_dofs(self) -> int:
        return self.mean.shape[0]

    @property
    def n_basis(self) -> int:
        return self.mean.shape[1]

    def block_covariances(self) -> np.ndarray:
        """Per-DoF diagonal blocks of Sigma_w, shape (D, M, M)."""
        d, m = self.mean.shape
        blocks = self.covariance.reshape(d, m, d, m)
        return blocks[np.arange(d), :, np.arange(d), :]

    def trajectory(self, basis: RBFBasis, phase) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance of X(z) at the given phases, each of shape (T, D)."""
        psi = basis(phase)
        mean = psi @ self.mean.T
        variance = np.einsum("tm,dmk,tk->td", psi, self.block_covariances(), psi)
        return mean, variance


def demo_phase(n_samples: int, timestamps=None) -> np.ndarray:
    """Phase of each demo sample: from time stamps when given, else uniform."""
    if timestamps is None:
        return np.linspace(0.0, 1.0, n_samples)
    t = np.asarray(timestamps, dtype=float)
    span = t[-1] - t[0]
    if t.shape != (n_samples,) or not np.all(np.isfinite(t)) or span <= 0 or np.any(np.diff(t) < 0):
        raise ValueError("time stamps must be finite, non-decreasing, span a positive time "
                         "and have one entry per sample")
    return (t - t[0]) / span


def fit_weights(basis: RBFBasis, phase: np.ndarray, values: np.ndarray,
                ridge: float = DEFAULT_RIDGE) -> np.ndarray:
    """Eq. 1: ridge-regression weights (Psi^T Psi + gamma I)^-1 Psi^T x, shape (D, M)."""
    psi = basis(phase)
    gram = psi.T @ psi + ridge * np.eye(basis.n_basis)
    return np.linalg.solve(gram, psi.T @ values).T


def train_promp(name: str, demos: Sequence[np.ndarray], basis: RBFBasis,
                timestamps: Sequence[np.ndarray] | None = None,
                dof_names: Sequence[str] | None = None,
                ridge: float = DEFAULT_RIDGE,
                covariance_regularization: float = DEFAULT_COVARIANCE_REGULARIZATION) -> ProMP:
    """Train one ProMP from demonstrations of possibly different lengths.

    Parameters
    ----------
    name : str
        Primitive name.
    demos : sequence of array_like, each (T_j,) or (T_j, D)
        Demonstrations; without time stamps each is taken as sampled uniformly
        over the movement.
    basis : RBFBasis
        The shared basis.
    timestamps : sequence of array_like (T_j,), optional
        Time stamps in seconds, one array per demo; they set the phase of each
        sample and the primitive's duration (mean and standard deviation).
    dof_names : sequence of str, optional
        DoF names (default ``dof0``, ``dof1``, ...).
    ridge : float
        Ridge parameter gamma of Eq. 1.
    covariance_regularization : float
        Added to the diagonal of Sigma_w, relative to the mean weight variance.

    Returns
    -------
    ProMP
    """
    if len(demos) == 0:
        raise ValueError(f"primitive {name!r} has no demonstrations")
    arrays = []
    for j, demo in enumerate(demos):
        x = np.asarray(demo, dtype=float)
        x = x[:, None] if x.ndim == 1 else x
        if x.ndim != 2 or x.shape[0] < 2:
            raise ValueError(f"primitive {name!r} demo {j}: expected shape (T,) or (T, D) "
                             f"with T >= 2, got {np.shape(demo)}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"primitive {name!r} demo {j}: contains NaN or Inf")
        arrays.append(x)
    n_dofs = arrays[0].shape[1]
    if any(x.shape[1] != n_dofs for x in arrays):
        raise ValueError(f"primitive {name!r}: demos have different numbers of DoFs "
                         f"{sorted({x.shape[1] for x in arrays})}")
    if timestamps is not None and len(timestamps) != len(arrays):
        raise ValueError(f"primitive {name!r}: {len(timestamps)} time stamp arrays "
                         f"for {len(arrays)} demos")
    weights, durations = [], []
    for j, x in enumerate(arrays):
        stamps = None if timestamps is None else timestamps[j]
        try:
            phase = demo_phase(x.shape[0], stamps)
        except ValueError as error:
            raise ValueError(f"primitive {name!r} demo {j}: {error}") from None
        if stamps is not None:
            durations.append(float(stamps[-1] - stamps[0]))
        weights.append(fit_weights(basis, phase, x, ridge).reshape(-1))
    weights = np.array(weights)
    mean = weights.mean(axis=0)
    if len(weights) > 1:
        covariance = np.cov(weights, rowvar=False)
    else:
        covariance = np.zeros((weights.shape[1], weights.shape[1]))
    spread = np.trace(covariance) / covariance.shape[0]
    covariance = 0.5 * (covariance + covariance.T)
    covariance += covariance_regularization * (spread if spread > 0 else 1e-3) * np.eye(len(mean))
    if dof_names is None:
        dof_names = [f"dof{i}" for i in range(n_dofs)]
    if len(dof_names) != n_dofs:
        raise ValueError(f"primitive {name!r}: {len(dof_names)} DoF names for {n_dofs} DoFs")
    return ProMP(name=str(name), mean=mean.reshape(n_dofs, basis.n_basis), covariance=covariance,
                 dof_names=tuple(str(n) for n in dof_names),
                 duration=float(np.mean(durations)) if durations else 1.0,
                 n_demos=len(arrays),
                 duration_std=float(np.std(durations, ddof=1)) if len(durations) > 1 else 0.0)
