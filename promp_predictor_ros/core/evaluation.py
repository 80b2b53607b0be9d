"""Feeding whole trajectories through a predictor and scoring it at observed fractions."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .metrics import band_scores_of, mahalanobis_of, mean_distance_of, remainder

#: The band metrics of :func:`evaluate_trajectory` (:func:`~.metrics.band_scores_of`), each a list over fractions
#: (``coverage`` and ``coverage_per_dof`` a map of such lists keyed by sigma).
BAND_METRICS = ("coverage", "coverage_per_dof", "half_width", "half_width_per_dof", "crps", "crps_per_dof", "nll",
                "reliability")
#: What the ``raw`` entry of a calibrated predictor's scores holds: every metric that depends on the variance.
RAW_METRICS = ("mahalanobis", *BAND_METRICS)


def observed_index(n_samples: int, fraction: float) -> int:
    """Index of the last sample observed when ``fraction`` of the movement is seen."""
    return int(round(fraction * (n_samples - 1)))


def score_predictions(predictions: Sequence, phase, values) -> dict:
    """Every metric of each prediction against the movement ``values`` at ``phase``, one entry per prediction.

    Returns
    -------
    dict
        ``mean_distance`` and ``mahalanobis``: a list of floats; the band
        metrics (:data:`BAND_METRICS`): ``coverage`` as {sigma: list}, the
        ``*_per_dof`` entries as lists of per-DoF lists, the rest as lists. When
        the predictions are calibrated, ``raw`` holds the band metrics and the
        Mahalanobis error of their raw predictions (the mean is the same).
    """
    raw = [getattr(p, "raw", None) for p in predictions]
    raw_remainders = ([remainder(r, phase, values) for r in raw] if raw and all(r is not None for r in raw)
                      else None)
    return score_remainders([remainder(p, phase, values) for p in predictions], raw_remainders)


def score_remainders(remainders: Sequence, raw_remainders: Sequence | None = None) -> dict:
    """:func:`score_predictions` of predictions given as their remainders (truth, mean, variance), each (T', D).

    ``raw_remainders``, the same of the raw predictions of calibrated ones, fills the ``raw`` entry.
    """
    scores = _scores(remainders)
    if raw_remainders is not None:
        raw_scores = _scores(raw_remainders)
        scores["raw"] = {name: raw_scores[name] for name in RAW_METRICS}
    return scores


def _scores(remainders) -> dict:
    bands = [band_scores_of(mean, variance, truth) for truth, mean, variance in remainders]
    scores = {"mean_distance": [mean_distance_of(mean, truth) for truth, mean, _ in remainders],
              "mahalanobis": [mahalanobis_of(mean, variance, truth) for truth, mean, variance in remainders]}
    for name in BAND_METRICS:
        if name in ("coverage", "coverage_per_dof"):
            scores[name] = {sigma: [band[name][sigma] for band in bands] for sigma in bands[0][name]}
        else:
            scores[name] = [band[name] for band in bands]
    return scores


def summarize_scores(per_trajectory: Sequence) -> dict:
    """The mean over trajectories of every metric of :func:`evaluate_trajectory`, and the worst coverage.

    Returns
    -------
    dict
        The same keys as one trajectory's scores (``raw`` when all have it),
        each the mean over the trajectories, plus ``worst_coverage``: {sigma:
        the lowest coverage of any trajectory at each fraction} (also in ``raw``).
    """
    summary = _mean_of(per_trajectory)
    if all("raw" in scores for scores in per_trajectory):
        summary["raw"] = _mean_of([scores["raw"] for scores in per_trajectory])
    return summary


def _mean_of(per_trajectory) -> dict:
    summary = {}
    for name, first in per_trajectory[0].items():
        if name == "raw" or any(name not in scores for scores in per_trajectory):    # e.g. a duration of some
            continue
        if isinstance(first, dict):
            summary[name] = {key: np.mean([s[name][key] for s in per_trajectory], axis=0).tolist() for key in first}
        else:
            summary[name] = np.mean([s[name] for s in per_trajectory], axis=0).tolist()
    summary["worst_coverage"] = {key: np.min([s["coverage"][key] for s in per_trajectory], axis=0).tolist()
                                 for key in per_trajectory[0]["coverage"]}
    return summary


def evaluate_trajectory(predictor, values, fractions: Sequence[float], phase=None) -> dict:
    """Feed ``values`` sample by sample from a reset predictor; score it at each fraction.

    Parameters
    ----------
    predictor : LibraryPredictor, BaselinePredictor or CalibratedPredictor
    values : array_like, shape (T,) or (T, D)
    fractions : sequence of float in (0, 1)
        Observed fractions of the movement at which the errors are recorded.
    phase : array_like, shape (T,), optional
        Phase of each sample (default: sample k at k / (T - 1)).

    Returns
    -------
    dict
        One entry per fraction of every metric (:func:`score_predictions`):
        ``mean_distance``, ``mahalanobis``, the band metrics and, for a
        calibrated predictor, ``raw``.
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
    return score_predictions([at_fraction[f] for f in fractions], phase, x)


def score_variants(scores) -> dict:
    """The scores of each variant of a predictor: ``{"calibrated": ..., "raw": ...}``, or ``{"raw": ...}`` alone
    when the predictor was not calibrated (the raw entry then holds every metric)."""
    if "raw" not in scores:
        return {"raw": scores}
    return {"calibrated": scores, "raw": scores["raw"]}


#: The columns :func:`band_table_text` can show: heading, the score's key and, for coverage, its sigma.
BAND_COLUMNS = {
    "cov1": ("coverage", "1"), "cov2": ("coverage", "2"), "cov3": ("coverage", "3"),
    "worst2": ("worst_coverage", "2"), "width": ("half_width", None), "crps": ("crps", None),
    "dur": ("duration", None),
}
#: The columns of :func:`band_table_text` unless told: ±2 sd coverage and CRPS.
DEFAULT_BAND_COLUMNS = ("cov2", "crps")


def band_table_text(entries, fractions, label_title: str = "trajectory", worst: bool = False,
                    columns: Sequence[str] = DEFAULT_BAND_COLUMNS) -> str:
    """A table of band metrics at each fraction, a line per entry and variant (calibrated, raw).

    Parameters
    ----------
    entries : iterable of (label, method, scores)
        ``scores`` as :func:`evaluate_trajectory` or :func:`summarize_scores` give them.
    fractions : sequence of float
    label_title : str
        Heading of the first column.
    worst : bool
        Also the lowest ±2 sd coverage of any trajectory (``scores`` from :func:`summarize_scores`; the scores of
        one trajectory show their own coverage there), after the first coverage column.
    columns : sequence of str
        Keys of :data:`BAND_COLUMNS`: ``cov1``/``cov2``/``cov3`` (coverage at ±1/2/3 sd), ``width`` (mean ±2 sd
        half-width, the sharpness), ``crps``, ``dur`` (the estimated duration, s, of a timed evaluation; the
        same in both variants).
    """
    names = list(columns)
    if worst and "worst2" not in names:
        first_coverage = max((i for i, name in enumerate(names) if name.startswith("cov")), default=-1)
        names.insert(first_coverage + 1, "worst2")
    headings = [f"{name}@{f:g}" for name in names for f in fractions]
    cell = max(len(h) for h in headings) + 1
    width = max([len(label_title)] + [len(label) for label, _, _ in entries]) + 2
    lines = [f"{label_title:<{width}}{'method':<10}{'variant':<12}" + "".join(f"{h:>{cell}}" for h in headings)]
    for label, method, scores in entries:
        for variant, values in score_variants(scores).items():
            cells = []
            for name in names:
                key, sigma = BAND_COLUMNS[name]
                if key == "worst_coverage":
                    series = values.get(key, values["coverage"])[sigma]
                else:
                    series = values.get(key, scores.get(key)) if sigma is None else values[key][sigma]
                style = ".3f" if key in ("coverage", "worst_coverage") else ".3g"
                cells += [f"{v:>{cell}{style}}" for v in series]
            lines.append(f"{label:<{width}}{method:<10}{variant:<12}" + "".join(cells))
    return "\n".join(lines)
