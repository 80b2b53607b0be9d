"""Scoring a prediction in time: a stamped trajectory fed through ``observe(t, y)``.

The prediction made with a fraction of the movement observed is compared with
the true remainder at the remainder's own time stamps (``evaluate_time``; past
the predicted end, the prediction's end value). With ``timing="true"`` the
predictor is given the trajectory's own duration (phase = t / duration, as the
known-phase evaluation of :mod:`.evaluation`); with ``"live"`` it estimates it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import StrEnum

import numpy as np
from scipy.special import ndtr

from .evaluation import observed_index


class Timing(StrEnum):
    """How a trajectory's time maps to phase: its own duration, or estimated online."""

    TRUE = "true"
    LIVE = "live"


#: Half-width, in standard deviations, of the band whose coverage is reported.
BAND_SIGMA = 2.0


def gaussian_crps(mean, variance, truth) -> np.ndarray:
    """CRPS of N(mean, variance) for ``truth``, elementwise (closed form), in the units of the data."""
    std = np.sqrt(variance)
    z = (truth - mean) / std
    density = np.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)
    return std * (z * (2.0 * ndtr(z) - 1.0) + 2.0 * density - 1.0 / math.sqrt(math.pi))


def score_in_time(prediction, times, truth) -> dict:
    """Errors of a timed prediction over the samples after its last observation.

    Parameters
    ----------
    prediction : TimedPrediction
    times : array_like, shape (T,)
        Seconds since the movement's first sample of each true sample.
    truth : array_like, shape (T, D)

    Returns
    -------
    dict
        ``mean_distance`` (mean Euclidean distance of the predicted mean),
        ``mahalanobis`` (Eq. 16 with the DoFs independent), ``coverage`` (fraction
        of samples and DoFs within ``BAND_SIGMA`` standard deviations), ``crps``
        (mean Gaussian CRPS over samples and DoFs).
    """
    times = np.asarray(times, dtype=float)
    truth = np.asarray(truth, dtype=float)
    later = times > prediction.observed_time
    if not np.any(later):
        raise ValueError(f"nothing left to predict after {prediction.observed_time:.3g} s")
    mean, variance = prediction.evaluate_time(times[later])
    truth = truth[later]
    error = truth - mean
    return {
        "mean_distance": float(np.mean(np.linalg.norm(error, axis=1))),
        "mahalanobis": float(np.mean(np.sqrt(np.sum(error ** 2 / variance, axis=1)))),
        "coverage": float(np.mean(np.abs(error) <= BAND_SIGMA * np.sqrt(variance))),
        "crps": float(np.mean(gaussian_crps(mean, variance, truth))),
    }


SCORES = ("mean_distance", "mahalanobis", "coverage", "crps")


def evaluate_in_time(predictor, times, values, fractions: Sequence[float], timing: str = Timing.LIVE) -> dict:
    """Feed a stamped trajectory through ``predictor.observe`` from a reset; score it at each fraction.

    Parameters
    ----------
    predictor : TimedPredictor
        With ``timing="true"`` its ``duration`` parameter is set to the
        trajectory's own for the run (and restored afterwards); with ``"live"``
        it runs as configured (``duration`` 0: estimated online).
    times : array_like, shape (T,)
        Time stamps in seconds, increasing; the movement starts at ``times[0]``.
    values : array_like, shape (T,) or (T, D)
    fractions : sequence of float in (0, 1)
        Observed fractions of the movement (by sample) at which to score.
    timing : 'true' or 'live'

    Returns
    -------
    dict
        Each of :data:`SCORES` and ``duration``, ``duration_std`` (the estimate at
        each fraction), one value per fraction, and ``true_duration``.
    """
    timing = Timing(timing)
    times = np.asarray(times, dtype=float).reshape(-1)
    x = np.asarray(values, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    n = x.shape[0]
    if times.shape != (n,) or not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise ValueError("time stamps must be finite, increasing and one per sample")
    elapsed = times - times[0]
    stops = {}
    for fraction in fractions:
        if not 0.0 < fraction < 1.0:
            raise ValueError(f"fraction {fraction} is not in (0, 1)")
        stops.setdefault(observed_index(n, fraction), []).append(fraction)
    if max(stops) >= n - 1:
        raise ValueError(f"a trajectory of {n} samples leaves nothing to predict at fraction {max(fractions)}")
    before = predictor.timing["duration"]
    if timing == Timing.TRUE:
        predictor.configure(duration=elapsed[-1])
    try:
        predictor.reset()
        at_fraction = {}
        for k in range(max(stops) + 1):
            prediction = predictor.observe(elapsed[k], x[k])
            for fraction in stops.get(k, ()):
                at_fraction[fraction] = prediction
    finally:
        predictor.configure(duration=before)
        predictor.reset()
    scores = [score_in_time(at_fraction[f], elapsed, x) for f in fractions]
    result = {name: [s[name] for s in scores] for name in SCORES}
    result["duration"] = [at_fraction[f].duration for f in fractions]
    result["duration_std"] = [at_fraction[f].duration_std for f in fractions]
    result["true_duration"] = float(elapsed[-1])
    return result
