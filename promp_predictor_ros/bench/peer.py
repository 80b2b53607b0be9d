"""The movement_primitives comparison: its ProMP trained on the same demos, and the latency of its step."""

from __future__ import annotations

import numpy as np

from .core_timing import time_steps
from .settings import BenchSettings


def train_peer(demos, n_basis: int, n_steps: int = 100):
    """movement_primitives' ProMP trained by its own ``imitate`` on one primitive's demos.

    The demos are resampled to ``n_steps`` samples each (its EM works on
    (n_steps D)-square matrices per demo).
    """
    from movement_primitives.promp import ProMP

    group = np.array([_resample(demo, n_steps) for demo in demos])          # (n_demos, n_steps, D)
    n_demos, n_steps, n_dofs = group.shape
    promp = ProMP(n_dims=n_dofs, n_weights_per_dim=n_basis)
    # imitate normalizes the time arrays in place: give it its own.
    promp.imitate(np.tile(np.linspace(0.0, 1.0, n_steps), (n_demos, 1)), group)
    return promp


def _resample(values, n_samples: int) -> np.ndarray:
    """``values`` (T, D), sampled uniformly over the movement, at ``n_samples`` uniform phases."""
    source = np.linspace(0.0, 1.0, len(values))
    target = np.linspace(0.0, 1.0, n_samples)
    return np.stack([np.interp(target, source, column) for column in np.asarray(values).T], axis=1)


def time_peer(promp, phases, values, observation_variance, settings: BenchSettings) -> dict:
    """Latency of the movement_primitives step at each checkpoint.

    One step: condition the trained ProMP on the latest observation (with the
    observation noise the library method assumes), then its mean and variance
    over the horizon.
    """
    horizon = np.linspace(0.0, 1.0, settings.horizon)
    observation_cov = np.diag(observation_variance)

    def step(phase, y):
        conditioned = promp.condition_position(y, y_cov=observation_cov, t=phase)
        conditioned.mean_trajectory(horizon)
        conditioned.var_trajectory(horizon)

    results = {}
    for k in settings.checkpoints:
        count = max(1, min(settings.peer_window, k // 2))
        results[k] = time_steps(step, phases[k - count:k], values[k - count:k])
    return results
