"""Scoring a prediction in time: a stamped trajectory fed through ``observe(t, y)``.

The prediction made with a fraction of the movement observed is compared with
the true remainder at the remainder's own time stamps (``evaluate_time``; past
the predicted end, the prediction's end value). With ``timing="true"`` the
predictor is given the trajectory's own duration (phase = t / duration, as the
known-phase evaluation of :mod:`.evaluation`); with ``"live"`` it estimates it.
The metrics are those of :func:`~.evaluation.evaluate_trajectory` (:mod:`.metrics`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from enum import StrEnum

import numpy as np

from .datasets import check_stamps
from .evaluation import observed_index, score_remainders


class Timing(StrEnum):
    """How a trajectory's time maps to phase: its own duration, or estimated online."""

    TRUE = "true"
    LIVE = "live"


def remainder_in_time(prediction, times, truth):
    """(truth, mean, variance), each (T', D), over the samples after the prediction's last observation.

    Parameters
    ----------
    prediction : TimedPrediction
    times : array_like, shape (T,)
        Seconds since the movement's first sample of each true sample.
    truth : array_like, shape (T, D)
    """
    times = np.asarray(times, dtype=float)
    truth = np.asarray(truth, dtype=float)
    later = times > prediction.observed_time
    if not np.any(later):
        raise ValueError(f"nothing left to predict after {prediction.observed_time:.3g} s")
    mean, variance = prediction.evaluate_time(times[later])
    return truth[later], mean, variance


def raw_prediction(prediction):
    """The timed prediction of the raw predictor under a calibrated one (the same time map), or None."""
    raw = getattr(prediction.source, "raw", None)
    return None if raw is None else dataclasses.replace(prediction, source=raw)


def score_in_time(predictions: Sequence, times, truth) -> dict:
    """Every metric of :func:`~.evaluation.score_predictions` of timed predictions over their remainders in time;
    ``raw`` when they are calibrated."""
    raw = [raw_prediction(p) for p in predictions]
    raw_remainders = ([remainder_in_time(r, times, truth) for r in raw] if raw and all(r is not None for r in raw)
                      else None)
    return score_remainders([remainder_in_time(p, times, truth) for p in predictions], raw_remainders)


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
        One entry per fraction of every metric (:func:`score_in_time`), and
        ``duration``, ``duration_std`` (the estimate at each fraction, s) and
        ``true_duration``.
    """
    timing = Timing(timing)
    x = np.asarray(values, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    n = x.shape[0]
    elapsed = check_stamps(np.asarray(times, dtype=float).reshape(-1), n)
    elapsed = elapsed - elapsed[0]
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
    predictions = [at_fraction[f] for f in fractions]
    result = score_in_time(predictions, elapsed, x)
    result["duration"] = [p.duration for p in predictions]
    result["duration_std"] = [p.duration_std for p in predictions]
    result["true_duration"] = float(elapsed[-1])
    return result
