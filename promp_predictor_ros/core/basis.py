"""Normalized Gaussian radial basis functions on the movement phase (Sec. II-A)."""

from __future__ import annotations

import numpy as np


class RBFBasis:
    """M normalized Gaussian RBFs on the phase z in [0, 1].

    The centers are spread evenly over [0, 1] with both ends included,
    ``c_m = m / (M - 1)`` for m = 0 .. M-1 (the paper's ``c_m = m / M`` would
    leave the start of the movement without a center of its own), and every
    Gaussian has the paper's variance ``h = 1 / M**2``. Each row is normalized
    so that the functions sum to one at every phase: adding ``v`` to every
    weight then shifts the trajectory by ``v`` (what Eqs. 8-9 rely on).

    Parameters
    ----------
    n_basis : int
        Number of basis functions M (at least 2).
    """

    def __init__(self, n_basis: int):
        if isinstance(n_basis, bool) or not isinstance(n_basis, (int, np.integer)) or n_basis < 2:
            raise ValueError(f"n_basis must be an integer >= 2, got {n_basis!r}")
        self.n_basis = int(n_basis)
        self.centers = np.linspace(0.0, 1.0, self.n_basis)
        self.variance = 1.0 / self.n_basis**2

    def __call__(self, phase) -> np.ndarray:
        """Evaluate the basis.

        Parameters
        ----------
        phase : float or array_like, shape (T,)
            Phases at which to evaluate; values outside [0, 1] are allowed
            (the functions extrapolate smoothly).

        Returns
        -------
        ndarray, shape (T, M)
            Row t holds Psi(z_t); a scalar phase gives shape (1, M).
        """
        return normalized_gaussians(phase, self.centers, self.variance)

    def __eq__(self, other) -> bool:
        return isinstance(other, RBFBasis) and other.n_basis == self.n_basis

    def __repr__(self) -> str:
        return f"RBFBasis(n_basis={self.n_basis})"


def normalized_gaussians(phase, centers, variance) -> np.ndarray:
    """Psi_m(z) = exp(-(z - c_m)^2 / 2h) / sum_k exp(-(z - c_k)^2 / 2h), shape (T, M) for T phases.

    The exponents are shifted by their row maximum before exponentiating, which
    keeps far-out phases from underflowing to 0/0.
    """
    psi = np.asarray(phase, dtype=float).reshape(-1, 1) - centers
    psi *= psi
    psi *= -0.5
    psi /= variance
    psi -= psi.max(axis=1, keepdims=True)
    np.exp(psi, out=psi)
    psi /= psi.sum(axis=1, keepdims=True)
    return psi
