"""The basis rows Psi(t_k) at each primitive's phase of the new sample (Sec. II-A)."""

from __future__ import annotations

import numpy as np

from ..basis import normalized_gaussians
from .twins import compiled_twin


def basis_row(model, settings, phases, psi):
    """Write Psi(z_n), the normalized Gaussians of :class:`~..basis.RBFBasis` at ``phases`` (N,), into ``psi``."""
    # Psi_m(t_k) = exp(-(t_k - c_m)^2 / 2h) / sum_j exp(-(t_k - c_j)^2 / 2h)
    psi[:] = normalized_gaussians(phases, model.centers, settings.basis_variance)


@compiled_twin
def basis_row_compiled(model, settings, phases, psi):
    """Write Psi(z_n), the normalized Gaussians of :class:`~..basis.RBFBasis` at ``phases`` (N,), into ``psi``."""
    for n in range(phases.size):
        normalized_row(model.centers, settings.basis_variance, phases[n], psi[n])


@compiled_twin
def normalized_row(centers, variance, phase, row):
    """Write Psi(phase) (M,) into ``row``."""
    for m in range(row.size):
        distance = phase - centers[m]
        row[m] = distance * distance * -0.5 / variance
    # Psi_m(t_k) = exp(-(t_k - c_m)^2 / 2h) / sum_j exp(-(t_k - c_j)^2 / 2h)
    row[:] = np.exp(row - row.max())
    row /= row.sum()
