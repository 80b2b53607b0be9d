"""The basis row Psi(t_k) at the phase of the new sample (Sec. II-A)."""

from __future__ import annotations

import numpy as np

from ..basis import normalized_gaussians
from .twins import compiled_twin


def basis_row(model, settings, phase, psi):
    """Write Psi(t_k), the normalized Gaussians of :class:`~..basis.RBFBasis` at ``phase``, into ``psi`` (M,)."""
    # Psi_m(t_k) = exp(-(t_k - c_m)^2 / 2h) / sum_j exp(-(t_k - c_j)^2 / 2h)
    psi[:] = normalized_gaussians(phase, model.centers, settings.basis_variance)[0]


@compiled_twin
def basis_row_compiled(model, settings, phase, psi):
    """Write Psi(t_k), the normalized Gaussians of :class:`~..basis.RBFBasis` at ``phase``, into ``psi`` (M,)."""
    for m in range(psi.size):
        distance = phase - model.centers[m]
        psi[m] = distance * distance * -0.5 / settings.basis_variance
    # Psi_m(t_k) = exp(-(t_k - c_m)^2 / 2h) / sum_j exp(-(t_k - c_j)^2 / 2h)
    psi[:] = np.exp(psi - psi.max())
    psi /= psi.sum()
