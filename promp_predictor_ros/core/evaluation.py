"""Feeding whole trajectories through a predictor and scoring it at observed fractions."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .metrics import mahalanobis_error, mean_distance


def observed_index(n_samples: int, fraction: float) -> int:
    """Index of the last sample observed when ``fraction`` of the movement is seen."""
    return int(round(fraction * (n_samples - 1)))


def evaluate_trajectory(predictor, values, fractions: Sequence[float], phase=None) -> dict:
    """Feed ``values`` sample by sample from a reset predictor; score it at each fraction.

    Parameters
    ----------
    predictor : LibraryPredictor or BaselinePredictor
    values : array_like, shape (T,) or (T, D)
    fractions : sequence of float in (0, 1)
        Observed fractions of the movement at which the errors are recorded.
    phase : array_like, shape (T,), optional
        Phase of each sample (default: sample k at k / (T - 1)).

    Returns
    -------
    dict
        ``mean_distance`` and ``mahalanobis``: one error per fraction.
    """
    x = np.asarray(values, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    n = x.shape[0]
    phase = np.linspace(0.0, 1.0, n) if phase is None else np.asarray(phase, dtype=float)
    stops = {}
    for fraction in fractions:
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"fraction {fraction} is not in (0, 1)")
        stops.setdefault(observed_index(n, fraction), []).append(fraction)
    last_stop = max(stops)
    if last_stop >= n - 1:
        raise ValueError(f"a trajectory of {n} samples leaves nothing to predict at fraction {max(fractions)}")
    predictor.reset()
    at_fraction = {}
    for k in range(last_stop + 1):
        prediction = predictor.update(phase[k], x[k])
        for fraction in stops.get(k, ()):
            at_fraction[fraction] = prediction
    return {
        "mean_distance": [mean_distance(at_fraction[f], phase, x) for f in fractions],
        "mahalanobis": [mahalanobis_error(at_fraction[f], phase, x) for f in fractions],
    }
