"""Probabilistic Movement Primitives: training by ridge regression (Sec. II-A, Eq. 1)."""

from __future__ import annotations

import math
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
    weight_scatter : ndarray, shape (D*M, D*M), or None
        Sufficient statistic of the demonstrations' weights w_j besides their mean and
        number: the scatter sum_j (w_j - mean)(w_j - mean)^T (the sum of the outer products
        less n mean mean^T, kept centred because that is exact in floating point). Zero for
        one demonstration. None: reconstructed from ``covariance`` when needed
        (:meth:`statistics`), as for a library file of version 1 or 2.
    timed_demos : int or None
        Demonstrations that had time stamps, the ones ``duration`` and ``duration_std``
        are over; None counts all ``n_demos`` (a file of version 1 or 2).
    """

    name: str
    mean: np.ndarray
    covariance: np.ndarray
    dof_names: tuple
    duration: float
    n_demos: int
    duration_std: float = 0.0
    weight_scatter: np.ndarray | None = None
    timed_demos: int | None = None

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

    def statistics(self, covariance_regularization: float = DEFAULT_COVARIANCE_REGULARIZATION) -> DemoStatistics:
        """The sufficient statistics of the demonstrations: stored, or reconstructed from mean, covariance and
        ``n_demos`` (version 1 and 2 files; :func:`scatter_from_covariance`)."""
        scatter = self.weight_scatter
        if scatter is None:
            scatter = scatter_from_covariance(self.covariance, self.n_demos, covariance_regularization)
        timed = self.n_demos if self.timed_demos is None else self.timed_demos
        return DemoStatistics(self.n_demos, self.mean.reshape(-1).copy(), np.array(scatter, dtype=float), timed,
                              self.duration if timed else 1.0, self.duration_std ** 2 * max(timed - 1, 0))

    def with_demonstration(self, weights: np.ndarray, duration: float | None,
                           covariance_regularization: float = DEFAULT_COVARIANCE_REGULARIZATION) -> ProMP:
        """This primitive with one more demonstration (its weights, (D, M), and duration in s or None).

        The statistics are updated in place of a retraining; with two or more demonstrations the
        covariance is the one :func:`train_promp` computes from the same demonstrations (to rounding), so a
        one-demonstration primitive's prior covariance is replaced by the second demonstration.
        """
        statistics = self.statistics(covariance_regularization)
        statistics.add(np.asarray(weights, dtype=float).reshape(-1), duration)
        return statistics.primitive(self.name, self.dof_names, self.n_basis, self.covariance,
                                    covariance_regularization)


@dataclass
class DemoStatistics:
    """Sufficient statistics of a primitive's demonstrations (Welford's running mean and scatter).

    Attributes
    ----------
    n_demos : int
    weight_mean : ndarray, shape (K,)
        Mean of the stacked weight vectors (K = D*M); times ``n_demos`` the sum of the weight vectors.
    weight_scatter : ndarray, shape (K, K)
        sum_j (w_j - mean)(w_j - mean)^T.
    timed_demos : int
        Demonstrations with time stamps.
    duration_mean : float
        Their mean duration in s (1.0 when there is none).
    duration_scatter : float
        sum_j (duration_j - duration_mean)^2 over the timed demonstrations.
    """

    n_demos: int
    weight_mean: np.ndarray
    weight_scatter: np.ndarray
    timed_demos: int
    duration_mean: float
    duration_scatter: float

    def add(self, weights: np.ndarray, duration: float | None) -> None:
        """Count one more demonstration: its stacked weights (K,) and its duration in s, or None."""
        self.n_demos += 1
        delta = weights - self.weight_mean
        self.weight_mean = self.weight_mean + delta / self.n_demos
        self.weight_scatter = self.weight_scatter + ((self.n_demos - 1) / self.n_demos) * np.outer(delta, delta)
        if duration is not None:
            self.timed_demos += 1
            if self.timed_demos == 1:
                self.duration_mean, self.duration_scatter = float(duration), 0.0
            else:
                step = duration - self.duration_mean
                self.duration_mean += step / self.timed_demos
                self.duration_scatter += step * (duration - self.duration_mean)

    def covariance(self, covariance_regularization: float = DEFAULT_COVARIANCE_REGULARIZATION) -> np.ndarray:
        """Sigma_w as :func:`train_promp` computes it: the sample covariance, regularized (needs two demos)."""
        if self.n_demos < 2:
            raise ValueError("a covariance from the demonstrations needs at least two of them")
        return regularized_covariance(self.weight_scatter / (self.n_demos - 1), covariance_regularization)

    def primitive(self, name: str, dof_names: Sequence[str], n_basis: int, one_demo_covariance: np.ndarray,
                  covariance_regularization: float = DEFAULT_COVARIANCE_REGULARIZATION) -> ProMP:
        """The primitive these statistics describe; ``one_demo_covariance`` is its covariance while it has one
        demonstration (a prior: the sample covariance needs two)."""
        covariance = (self.covariance(covariance_regularization) if self.n_demos > 1
                      else np.array(one_demo_covariance, dtype=float))
        stamped = self.timed_demos > 0
        return ProMP(name=name, mean=self.weight_mean.reshape(len(dof_names), n_basis).copy(),
                     covariance=covariance, dof_names=tuple(dof_names),
                     duration=float(self.duration_mean) if stamped else 1.0, n_demos=int(self.n_demos),
                     duration_std=(math.sqrt(max(self.duration_scatter, 0.0) / (self.timed_demos - 1))
                                   if self.timed_demos > 1 else 0.0),
                     weight_scatter=self.weight_scatter.copy(), timed_demos=int(self.timed_demos))


def regularized_covariance(covariance: np.ndarray,
                           covariance_regularization: float = DEFAULT_COVARIANCE_REGULARIZATION) -> np.ndarray:
    """Symmetrize a weight covariance and add ``covariance_regularization`` times its mean per-weight variance
    (absolute 1e-3 of that when it is 0) to the diagonal."""
    spread = np.trace(covariance) / covariance.shape[0]
    covariance = 0.5 * (covariance + covariance.T)
    return covariance + covariance_regularization * (spread if spread > 0 else 1e-3) * np.eye(len(covariance))


def scatter_from_covariance(covariance: np.ndarray, n_demos: int,
                            covariance_regularization: float = DEFAULT_COVARIANCE_REGULARIZATION) -> np.ndarray:
    """The weight scatter behind a covariance :func:`train_promp` made from ``n_demos`` demonstrations.

    Undoes :func:`regularized_covariance` (exact for a primitive trained with the same
    regularization) and scales by ``n_demos - 1``; zero for one demonstration. A covariance
    made otherwise can leave a reconstruction that is not positive semi-definite: its negative
    eigenvalues are then set to 0.
    """
    size = covariance.shape[0]
    if n_demos < 2:
        return np.zeros((size, size))
    spread = np.trace(covariance) / (size * (1.0 + covariance_regularization))
    sample = covariance - covariance_regularization * spread * np.eye(size)
    try:
        np.linalg.cholesky(sample + 1e-9 * max(spread, 1e-300) * np.eye(size))
    except np.linalg.LinAlgError:
        values, vectors = np.linalg.eigh(0.5 * (sample + sample.T))
        sample = (vectors * np.clip(values, 0.0, None)) @ vectors.T
    return (n_demos - 1) * 0.5 * (sample + sample.T)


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


def demo_weights(name: str, index: int, demo, basis: RBFBasis, stamps=None, n_dofs: int | None = None,
                 ridge: float = DEFAULT_RIDGE) -> tuple[np.ndarray, float | None]:
    """Check one demonstration and fit its weights (Eq. 1).

    Returns
    -------
    weights : ndarray, shape (D, M)
    duration : float or None
        Its duration in s when it has time stamps.

    Raises
    ------
    ValueError
        Naming the primitive and the demonstration: not (T,) or (T, D) with T >= 2, NaN or Inf,
        another number of DoFs than ``n_dofs``, or bad time stamps.
    """
    x = np.asarray(demo, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    if x.ndim != 2 or x.shape[0] < 2:
        raise ValueError(f"primitive {name!r} demo {index}: expected shape (T,) or (T, D) "
                         f"with T >= 2, got {np.shape(demo)}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"primitive {name!r} demo {index}: contains NaN or Inf")
    if n_dofs is not None and x.shape[1] != n_dofs:
        raise ValueError(f"primitive {name!r} demo {index}: {x.shape[1]} DoFs, expected {n_dofs}")
    try:
        phase = demo_phase(x.shape[0], stamps)
    except ValueError as error:
        raise ValueError(f"primitive {name!r} demo {index}: {error}") from None
    duration = None if stamps is None else float(stamps[-1] - stamps[0])
    return fit_weights(basis, phase, x, ridge), duration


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
    if timestamps is not None and len(timestamps) != len(demos):
        raise ValueError(f"primitive {name!r}: {len(timestamps)} time stamp arrays "
                         f"for {len(demos)} demos")
    weights, durations, n_dofs = [], [], None
    for j, demo in enumerate(demos):
        fitted, duration = demo_weights(name, j, demo, basis, None if timestamps is None else timestamps[j],
                                        ridge=ridge)
        if n_dofs is not None and fitted.shape[0] != n_dofs:
            raise ValueError(f"primitive {name!r}: demos have different numbers of DoFs "
                             f"{sorted({n_dofs, fitted.shape[0]})}")
        n_dofs = fitted.shape[0]
        weights.append(fitted.reshape(-1))
        if duration is not None:
            durations.append(duration)
    weights = np.array(weights)
    mean = weights.mean(axis=0)
    if len(weights) > 1:
        covariance = np.cov(weights, rowvar=False)
    else:
        covariance = np.zeros((weights.shape[1], weights.shape[1]))
    covariance = regularized_covariance(covariance, covariance_regularization)
    centred = weights - mean
    if dof_names is None:
        dof_names = [f"dof{i}" for i in range(n_dofs)]
    if len(dof_names) != n_dofs:
        raise ValueError(f"primitive {name!r}: {len(dof_names)} DoF names for {n_dofs} DoFs")
    return ProMP(name=str(name), mean=mean.reshape(n_dofs, basis.n_basis), covariance=covariance,
                 dof_names=tuple(str(n) for n in dof_names),
                 duration=float(np.mean(durations)) if durations else 1.0,
                 n_demos=len(weights),
                 duration_std=float(np.std(durations, ddof=1)) if len(durations) > 1 else 0.0,
                 weight_scatter=centred.T @ centred, timed_demos=len(durations))
