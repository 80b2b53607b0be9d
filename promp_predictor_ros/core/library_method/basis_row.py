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
    """Write Psi(phase) (M,) into ``row``, for evenly spaced ``centers`` (those of :class:`~..basis.RBFBasis`).

    Two exponentials per row instead of M: e_k = exp(-(z - c_k)^2 / 2h) relative to the center c_j nearest to z
    (the largest, which keeps every e_k <= 1), by the ratios of neighbours, which themselves change by a
    constant factor.
    """
    size = row.size                                                # RBFBasis has at least two centers
    spacing = centers[1] - centers[0]
    nearest = min(max(int(np.rint((phase - centers[0]) / spacing)), 0), size - 1)
    offset = phase - centers[nearest]
    half_step = 0.5 * spacing * spacing
    # e_{k+1} / e_k = exp((d (z - c_k) - d^2 / 2) / h), e_{k-1} / e_k = exp((-d (z - c_k) - d^2 / 2) / h) (d: spacing),
    # each ratio times exp(-d^2 / h) one center further out
    decay = np.exp(-2.0 * half_step / variance)
    row[nearest] = 1.0
    ratio = np.exp((spacing * offset - half_step) / variance)
    for k in range(nearest, size - 1):
        row[k + 1] = row[k] * ratio
        ratio *= decay
    ratio = np.exp((-spacing * offset - half_step) / variance)
    for k in range(nearest, 0, -1):
        row[k - 1] = row[k] * ratio
        ratio *= decay
    # Psi_m(t_k) = e_m / sum_j e_j
    total = 0.0
    for k in range(size):
        total += row[k]
    for k in range(size):
        row[k] /= total
