"""A recursive calibration layer over either predictor: it rescales the predicted variance, never the mean.

Two parts, one learned at training time and one online.

**The spread** s_d(l): by how much the raw variance of DoF d must grow, at the
lead l (phase ahead of the last sample), for the raw bands to hold the
library's own demonstrations when each is left out of training in turn
(:func:`leave_one_out_spreads`; linear between the leads
:data:`~.library.SPREAD_LEADS`), with a row per range of the observed phase
(:data:`~.library.SPREAD_ROW_PHASES`: before and after half the movement): the
first row pooled over every observed phase, a later one the larger of that and
the errors of the predictions observed in its range alone. For the library
method with time-stamped demos there are two: one learned at the true phase and
one with the duration estimated online (:data:`SPREAD_TIMINGS`; at least the true
phase's); the bands use
the one of how the predictor is fed (:meth:`CalibratedPredictor.use_spread`: the
true phase's for ``update(phase, y)`` and for a fixed duration, the live one for
``observe(t, y)`` with the duration estimated). The bands use the row of the last
sample's phase; the online level below is learned against the first row. It is a
property of the library and the method, stored in the library file
(``calibration_spreads``, ``live_calibration_spreads``, optional); a library
without it has s = 1.

**The online level.** Every new sample tests what earlier predictions of the
same movement said about it. :class:`CalibratedPredictor` keeps the predictions
made every :data:`SNAPSHOT_SPACING` of phase (from :data:`FIRST_SNAPSHOT_PHASE`
on, over the last :data:`MAX_LEAD`), on their horizon grid, with variance
s(l) v (s the spread's first row). When a sample y arrives at phase z it reads, from each kept prediction
made at phase a, the mean m and that variance v at z: an innovation e = y - m at
the lead l = z - a. The model: the variance is still off by a factor per DoF d
that grows linearly with the lead,

    v_cal(l) = F_d(l) s_d(l) v_raw,    F_d(l) = a_d (1 + g l),

with g one of :data:`GROWTH_RATES`, or of the method's
:data:`SPREAD_GROWTH_RATES` when the library has a spread for it: for the
library method g = 0, as the spread already says how the variance grows with the
lead and a growth chosen from the short leads tested early in a movement widens
the long ones too much; the baseline keeps the choice (its spread alone leaves
movements not in the library under-covered early). For each rate g_j the level a_jd is the
mean of the standardized squared innovations, with forgetting and a pull toward
1 (the spread's variance):

    N_jd <- f N_jd + w sum_innovations e^2 / (v (1 + g_j l)),
    W    <- f W    + w (number of innovations),
    a_jd = (N_jd + p) / (W + p),

with w the sample's phase step in units of PHASE_UNIT (so that the sample rate
does not matter), f = ``calibration_forgetting`` ** w and p =
``calibration_prior_weight``. The rate in use is the one whose bands have
predicted the innovations best so far: each new sample's innovations are
scored by their Gaussian log-likelihood under each rate's current levels, and
the scores summed with the same forgetting (a prequential score). Before any
evidence the bands are the spread's (a = 1, g = 0).

The prediction returned after the sample has variance v_cal at every phase
(lead from the sample; phases already observed take lead 0); the mean and all
else are the raw prediction's. The per-sample cost is O((J K + T) D) for J rates,
K = MAX_LEAD / SNAPSHOT_SPACING kept predictions, horizon T and D DoFs, however
many samples came before; the two steps (:data:`CALIBRATION_KERNELS`) run in
numpy or compiled by numba, as the wrapped predictor's kernel.
:meth:`CalibratedPredictor.reset` (a new movement) starts the statistics over.
"""

from __future__ import annotations

from bisect import bisect_right
from collections import namedtuple
from dataclasses import dataclass, fields

import numpy as np

from .library import SPREAD_LEADS, SPREAD_ROW_PHASES, ProMPLibrary
from .library_method import Kernel
from .library_method.twins import NUMBA_IMPORT_ERROR, compiled_twin
from .parameters import METHODS, PHASE_UNIT, validate_parameters
from .predictors import Prediction, make_predictor
from .timed_evaluation import Timing
from .timing import make_timed_predictor

#: Phase between the predictions kept to test later samples against.
SNAPSHOT_SPACING = 0.02
#: Predictions made before this phase are not kept: with so little of the movement seen they are mostly the
#: library's prior, and their errors say little about the predictions made later.
FIRST_SNAPSHOT_PHASE = 0.1
#: The longest lead at which a kept prediction is tested.
MAX_LEAD = 0.5
#: The growth rates g (per unit of phase ahead) among which the calibration chooses for a library without a spread.
GROWTH_RATES = (0.0, 1.0, 3.0, 10.0, 30.0)
#: The growth rates per method when the library has a spread for it: for the library method none (the spread's
#: growth with the lead alone), for the baseline the same choice as without a spread.
SPREAD_GROWTH_RATES = {"library": (0.0,), "baseline": GROWTH_RATES}
#: Bounds of the level a: the band's variance shrinks or widens at most this much.
LEVEL_BOUNDS = (1e-3, 1e6)

#: First and last phase observed of the leave-one-demo-out predictions.
SPREAD_OBSERVED = (0.1, 0.9)
#: Phase between the leave-one-demo-out predictions.
SPREAD_STEP = 0.02
#: The coverage the leave-one-demo-out spread gives its errors at +-2 sd.
SPREAD_COVERAGE = 0.954
#: Fewest errors at a lead for a row of the spread to have its own factor there (else the pooled one).
SPREAD_ROW_ERRORS = 20
#: The timings of the leave-one-demo-out predictions per method when the demos have time stamps: for the
#: library method also live (the duration estimated online, as the node runs), a spread of its own for bands fed
#: live; the baseline the true phase alone.
SPREAD_TIMINGS = {"library": (Timing.TRUE, Timing.LIVE), "baseline": (Timing.TRUE,)}

_N_SNAPSHOTS = int(round(MAX_LEAD / SNAPSHOT_SPACING)) + 1


def calibrated_variance(variance, level, growth: float, lead) -> np.ndarray:
    """a (1 + g l) v for variances v (T, D), levels a (D,) and leads l (T,) (negative leads count as 0)."""
    return variance * (level * (1.0 + growth * np.maximum(np.asarray(lead, dtype=float), 0.0))[:, None])


# --------------------------------------------------------------------------- the kernels
# Each step twice with one signature: numpy, and explicit loops compiled by numba (``*_compiled``).
def learn_errors(grid, snapshot_phase, snapshot_mean, snapshot_variance, phase, y, weight, rates, decay,
                 prior_weight, error_sums, totals, scores, levels) -> int:
    """Test the kept predictions against the sample ``y`` (D,) at ``phase``; the statistics in place.

    ``grid`` (T,) is the horizon grid of the kept predictions (``snapshot_mean`` and ``snapshot_variance``,
    each (K, T, D), made at ``snapshot_phase`` (K,), NaN for an empty slot); ``weight`` the sample's phase step
    in units of PHASE_UNIT, ``decay`` the forgetting over it. Updated in place: ``error_sums`` N (J, D),
    ``totals`` [W], ``scores`` (J,) and ``levels`` a (J, D). Returns the index of the rate in use.
    """
    lead = phase - snapshot_phase
    tested = lead <= MAX_LEAD                                                      # False for empty (NaN) slots
    count = int(np.count_nonzero(tested))
    if weight <= 0.0 or phase > grid[-1] or count == 0:
        return int(np.argmax(scores))
    # Every kept prediction shares the horizon grid: one interpolation index for all of them (empty slots
    # hold a mean 0 and a variance 1 and are left out below).
    index = min(int(np.searchsorted(grid, phase, side="right")) - 1, len(grid) - 2)
    upper = (phase - grid[index]) / (grid[index + 1] - grid[index])
    mean = snapshot_mean[:, index] * (1.0 - upper) + snapshot_mean[:, index + 1] * upper
    variance = snapshot_variance[:, index] * (1.0 - upper) + snapshot_variance[:, index + 1] * upper
    standardized = (y - mean) ** 2 / variance                                      # e^2 / v, (K, D)
    shape = 1.0 + rates[:, None] * np.where(tested, lead, 0.0)                     # (J, K)
    shaped = (tested / shape) @ standardized                                       # sum_k e^2 / (v shape)
    log_shape = np.log(shape) @ tested                                             # sum_k log shape
    # Score each rate's current levels on these innovations before learning from them:
    # the Gaussian log-likelihood -1/2 sum_k,d [log(a_jd shape_jk) + e^2 / (v a_jd shape_jk)].
    log_likelihood = -0.5 * (len(y) * log_shape + count * np.log(levels).sum(axis=1) + (shaped / levels).sum(axis=1))
    scores *= decay
    scores += weight * log_likelihood
    error_sums *= decay
    error_sums += weight * shaped
    totals[0] = decay * totals[0] + weight * count
    evidence = totals[0] + prior_weight
    if evidence > 0.0:
        np.clip((error_sums + prior_weight) / evidence, LEVEL_BOUNDS[0], LEVEL_BOUNDS[1], out=levels)
    return int(np.argmax(scores))


def learn_errors_compiled(grid, snapshot_phase, snapshot_mean, snapshot_variance, phase, y, weight, rates, decay,
                          prior_weight, error_sums, totals, scores, levels) -> int:
    """:func:`learn_errors` in loops."""
    n_snapshots, n_grid, n_dofs = snapshot_mean.shape
    n_rates = rates.shape[0]
    best = 0
    for j in range(1, n_rates):
        if scores[j] > scores[best]:
            best = j
    if weight <= 0.0 or phase > grid[n_grid - 1]:
        return best
    index = n_grid - 2
    for t in range(1, n_grid - 1):
        if grid[t] > phase:
            index = t - 1
            break
    upper = (phase - grid[index]) / (grid[index + 1] - grid[index])
    shaped = np.zeros((n_rates, n_dofs))
    log_shape = np.zeros(n_rates)
    inverse_shape = np.empty(n_rates)
    count = 0
    for k in range(n_snapshots):
        lead = phase - snapshot_phase[k]
        if not lead <= MAX_LEAD:                                                   # also an empty (NaN) slot
            continue
        count += 1
        for j in range(n_rates):
            shape = 1.0 + rates[j] * lead
            log_shape[j] += np.log(shape)
            inverse_shape[j] = 1.0 / shape
        for d in range(n_dofs):
            mean = snapshot_mean[k, index, d] * (1.0 - upper) + snapshot_mean[k, index + 1, d] * upper
            variance = snapshot_variance[k, index, d] * (1.0 - upper) + snapshot_variance[k, index + 1, d] * upper
            standardized = (y[d] - mean) ** 2 / variance
            for j in range(n_rates):
                shaped[j, d] += standardized * inverse_shape[j]
    if count == 0:
        return best
    totals[0] = decay * totals[0] + weight * count
    evidence = totals[0] + prior_weight
    for j in range(n_rates):
        log_likelihood = n_dofs * log_shape[j]
        for d in range(n_dofs):
            log_likelihood += count * np.log(levels[j, d]) + shaped[j, d] / levels[j, d]
        scores[j] = decay * scores[j] - 0.5 * weight * log_likelihood
        for d in range(n_dofs):
            error_sums[j, d] = decay * error_sums[j, d] + weight * shaped[j, d]
            if evidence > 0.0:
                levels[j, d] = min(max((error_sums[j, d] + prior_weight) / evidence, LEVEL_BOUNDS[0]),
                                   LEVEL_BOUNDS[1])
    best = 0
    for j in range(1, n_rates):
        if scores[j] > scores[best]:
            best = j
    return best


def calibrate(variance, grid, observed_phase, level, growth, spread, out) -> None:
    """``out`` (T, D) = a (1 + g l) s(l) v: the raw variance ``variance`` times the ``spread`` (D, L) at leads
    l = ``grid`` - ``observed_phase`` (:func:`spread_at`) and :func:`calibrated_variance`'s factor."""
    lead = grid - observed_phase
    factor = spread_at(spread, lead) * (level * (1.0 + growth * np.maximum(lead, 0.0))[:, None])
    np.multiply(variance, factor, out=out)


def calibrate_compiled(variance, grid, observed_phase, level, growth, spread, out) -> None:
    """:func:`calibrate` in loops (the spread's leads are :data:`SPREAD_LEADS`, evenly spaced from 0)."""
    n_grid, n_dofs = variance.shape
    n_leads = spread.shape[1]
    spacing = SPREAD_LEADS[-1] / (n_leads - 1)
    for t in range(n_grid):
        lead = max(grid[t] - observed_phase, 0.0)
        position = min(lead, SPREAD_LEADS[-1]) / spacing
        node = min(int(position), n_leads - 2)
        upper = position - node
        factor = 1.0 + growth * lead
        for d in range(n_dofs):
            spread_factor = spread[d, node] * (1.0 - upper) + spread[d, node + 1] * upper
            out[t, d] = variance[t, d] * (spread_factor * (level[d] * factor))


CalibrationKernel = namedtuple("CalibrationKernel", ("learn_errors", "calibrate"))

#: The calibration's steps per kernel of the library method (:class:`~.library_method.Kernel`); the
#: compiled ones when numba imports.
CALIBRATION_KERNELS = {Kernel.NUMPY: CalibrationKernel(learn_errors, calibrate)}
if NUMBA_IMPORT_ERROR is None:
    CALIBRATION_KERNELS[Kernel.COMPILED] = CalibrationKernel(compiled_twin(learn_errors_compiled),
                                                             compiled_twin(calibrate_compiled))


def leave_one_out_spreads(method: str, demos, timestamps=None, n_basis: int = 25, dof_names=None, timings=None,
                          **params) -> dict:
    """Per timing, the variance factor (R, D, L), per range of the observed phase (:data:`SPREAD_ROW_PHASES`)
    and at the leads :data:`SPREAD_LEADS`, that makes the raw bands of ``method`` hold demonstrations the
    library was not trained on: ``{Timing: spread}``.

    For every demo of every primitive with at least 3 demos, the library is trained without it and the raw
    method (``params``) predicts it from every :data:`SPREAD_STEP` of phase observed in
    :data:`SPREAD_OBSERVED`, once per timing of ``timings`` (default the method's :data:`SPREAD_TIMINGS` with
    ``timestamps``, the true phase alone without): ``true``, at the demo's own phase; ``live``, fed by its
    time stamps through :class:`~.timing.TimedPredictor` with the duration estimated online (as the node
    runs), the errors at its true remainder in time and their leads in the estimated phase. Per timing, at
    each lead node the pooled factor is the one whose ±2 sd band holds :data:`SPREAD_COVERAGE` of the
    standardized errors within half a node's spacing (over all primitives, demos and observed phases), at
    least 1: the first row. A later row r's factor is the larger of the pooled one and the same quantile over
    the predictions observed in its range alone (at least :data:`SPREAD_ROW_ERRORS` errors; the pooled one
    without). A node with no errors takes the previous lead's. The live spread is, per row, DoF and lead, the
    larger of the live errors' factor and the true phase's when both are learned: a live feed has the true
    phase's errors and the duration estimate's (the live errors' factor alone is smaller in places; LASA's
    held-out demos under live timing: 0.85 at 50 % with it, 0.89 with the larger). Without a primitive of 3
    demos it is all ones (the raw band).
    """
    if timings is None:
        timings = (Timing.TRUE,) if timestamps is None else SPREAD_TIMINGS[method]
    timings = tuple(Timing(t) for t in timings)
    if Timing.LIVE in timings and timestamps is None:
        raise ValueError("a spread with live timing needs the demos' time stamps")
    names = list(demos)
    first = np.asarray(demos[names[0]][0], dtype=float)
    n_dofs = 1 if first.ndim == 1 else first.shape[1]
    errors = {timing: [[[] for _ in SPREAD_LEADS] for _ in SPREAD_ROW_PHASES] for timing in timings}
    for name in names:
        group = demos[name]
        if len(group) < 3:
            continue
        for i in range(len(group)):
            kept = {**demos, name: [d for j, d in enumerate(group) if j != i]}
            stamps = None if timestamps is None else {
                **timestamps, name: [t for j, t in enumerate(timestamps[name]) if j != i]}
            library = ProMPLibrary.train(kept, n_basis=n_basis, timestamps=stamps, dof_names=dof_names)
            values = np.asarray(group[i], dtype=float).reshape(len(group[i]), -1)
            if timestamps is None:
                times = np.linspace(0.0, 1.0, len(values))
            else:
                times = np.asarray(timestamps[name][i], dtype=float)
                times = times - times[0]
            phase = times / times[-1]
            stops = np.searchsorted(phase, np.arange(SPREAD_OBSERVED[0], SPREAD_OBSERVED[1] + 1e-9, SPREAD_STEP))
            if Timing.TRUE in timings:
                predictor = make_predictor(method, library, **params)
                for k, prediction in _predictions_at_stops(predictor, phase, values, stops):
                    mean, variance = prediction.evaluate(phase[k + 1:])
                    _add_errors(errors[Timing.TRUE], values[k + 1:], mean, variance, phase[k + 1:] - phase[k],
                                phase[k])
            if Timing.LIVE in timings:
                timed = make_timed_predictor(method, library, **params)
                for k, prediction in _timed_predictions_at_stops(timed, times, values, stops):
                    mean, variance = prediction.evaluate_time(times[k + 1:])
                    _add_errors(errors[Timing.LIVE], values[k + 1:], mean, variance,
                                (times[k + 1:] - times[k]) * prediction.phase_rate, prediction.source.observed_phase)
    spreads = {timing: _spread_rows(errors[timing], n_dofs) for timing in timings}
    if Timing.TRUE in spreads and Timing.LIVE in spreads:
        spreads[Timing.LIVE] = np.maximum(spreads[Timing.LIVE], spreads[Timing.TRUE])
    return spreads


def _add_errors(errors, truth, mean, variance, lead, observed_phase) -> None:
    """File the standardized errors |truth - mean| / sd (T', D) of one prediction, made at ``observed_phase``,
    in ``errors`` (per row, per lead node) by their leads (T',)."""
    z = np.abs(truth - mean) / np.sqrt(variance)
    node = np.rint(lead / (SPREAD_LEADS[1] - SPREAD_LEADS[0])).astype(int)
    row = max(int(np.searchsorted(SPREAD_ROW_PHASES, observed_phase, side="right")) - 1, 0)
    for column in np.unique(node[(node >= 0) & (node < len(SPREAD_LEADS))]):
        errors[row][column].append(z[node == column])


def _spread_rows(errors, n_dofs: int) -> np.ndarray:
    """The spread (R, D, L) of the errors per row and lead node: the pooled first row, each later row the
    larger of it and its own (see :func:`leave_one_out_spreads`)."""
    pooled = _spread_of([[e for row in errors for e in row[column]] for column in range(len(SPREAD_LEADS))],
                        np.ones((n_dofs, len(SPREAD_LEADS))))
    return np.stack([pooled] + [np.maximum(pooled, _spread_of(row, pooled, SPREAD_ROW_ERRORS))
                                for row in errors[1:]])


def _timed_predictions_at_stops(predictor, times, values, stops):
    """(k, timed prediction after the samples up to k, fed by ``times``) for every k of ``stops`` below the last
    sample; the duration estimated online from a reset."""
    predictor.configure(duration=0.0)
    predictor.reset()
    yield from _fed_at_stops(predictor.observe, times, values, stops)


def _predictions_at_stops(predictor, phase, values, stops):
    """(k, prediction after the samples up to k) for every k of ``stops`` below the last sample.

    The baseline conditions on all its samples from scratch after each one, so it is conditioned once per stop
    (:meth:`BaselinePredictor.condition_history`, the same prediction as feeding every sample in turn, in O(k)
    instead of O(k^2)); the library method is fed every sample up to the last stop.
    """
    if hasattr(predictor, "condition_history"):
        for k in sorted({int(k) for k in stops if k < len(phase) - 1}):
            yield k, predictor.condition_history(phase[:k + 1], values[:k + 1])
        return
    yield from _fed_at_stops(predictor.update, phase, values, stops)


def _fed_at_stops(feed, arguments, values, stops):
    """(k, ``feed(arguments[k], values[k])``) for every k of ``stops`` below the last sample, every sample up to
    the last stop fed in turn."""
    stops = {int(k) for k in stops if k < len(arguments) - 1}
    for k in range(max(stops) + 1 if stops else 0):
        prediction = feed(arguments[k], values[k])
        if k in stops:
            yield k, prediction


def _spread_of(cells, fallback, least: int = 1) -> np.ndarray:
    """Per lead node, the factor (D, L) whose ±2 sd band holds SPREAD_COVERAGE of the node's errors (a list of
    (n, D) arrays per node), at least 1; a node with fewer than ``least`` errors takes ``fallback``'s, the
    first node with none the previous node's."""
    spread = np.array(fallback, dtype=float)
    for column, cell in enumerate(cells):
        if sum(len(e) for e in cell) >= least:
            quantile = np.quantile(np.concatenate(cell), SPREAD_COVERAGE, axis=0)
            spread[:, column] = np.maximum(1.0, (quantile / 2.0) ** 2)
        elif column and least == 1:
            spread[:, column] = spread[:, column - 1]
    return spread


def with_calibration_spreads(library: ProMPLibrary, demos, timestamps=None, methods=METHODS,
                              method_params=None) -> ProMPLibrary:
    """``library`` with the :func:`leave_one_out_spreads` of each of ``methods`` (``method_params``: each
    method's parameters), from the ``demos`` (and ``timestamps``) it was trained on: the true phase's as its
    ``calibration_spreads``, the live timing's (where learned) as its ``live_calibration_spreads``."""
    method_params = method_params or {}
    spreads = {method: leave_one_out_spreads(method, demos, timestamps, n_basis=library.basis.n_basis,
                                             dof_names=library.dof_names, **method_params.get(method, {}))
               for method in methods}
    true = {method: by_timing[Timing.TRUE] for method, by_timing in spreads.items()}
    live = {method: by_timing[Timing.LIVE] for method, by_timing in spreads.items() if Timing.LIVE in by_timing}
    kept_live = {method: spread for method, spread in library.live_calibration_spreads.items() if method not in true}
    return library.replaced(calibration_spreads={**library.calibration_spreads, **true},
                            live_calibration_spreads={**kept_live, **live})


def spread_at(spread, lead) -> np.ndarray:
    """The spread (D, L) at leads (T,), shape (T, D): linear between the nodes, held at the end nodes outside
    them (negative leads count as 0)."""
    lead = np.clip(np.asarray(lead, dtype=float), 0.0, SPREAD_LEADS[-1])
    return np.stack([np.interp(lead, SPREAD_LEADS, factor) for factor in spread], axis=1)


@dataclass
class CalibratedPrediction(Prediction):
    """A :class:`Prediction` with calibrated variance (see :func:`calibrated_variance`).

    Attributes
    ----------
    raw : Prediction
        The predictor's own prediction (the same mean, the raw variance).
    spread : ndarray, shape (D, L)
        s_d at the leads :data:`~.library.SPREAD_LEADS`, the row of the observed phase (ones: the library has
        none).
    level : ndarray, shape (D,)
        a_d: the variance factor at lead 0.
    growth : float
        g: the factor's growth per unit of phase ahead of ``observed_phase``.
    """

    raw: Prediction | None = None
    level: np.ndarray | None = None
    growth: float = 0.0
    spread: np.ndarray | None = None

    def evaluate(self, phase) -> tuple[np.ndarray, np.ndarray]:
        """Mean and calibrated variance (each (T, D)) at arbitrary phases."""
        mean, variance = self.raw.evaluate(phase)
        lead = np.asarray(phase, dtype=float).reshape(-1) - self.observed_phase
        variance = variance * spread_at(self.spread, lead)
        return mean, calibrated_variance(variance, self.level, self.growth, lead)


_PREDICTION_FIELDS = tuple(f.name for f in fields(Prediction))


class CalibratedPredictor:
    """Either predictor with its variance calibrated online (see the module's description).

    Parameters
    ----------
    predictor : LibraryPredictor or BaselinePredictor
        Built with ``calibration`` on and the calibration parameters it is to
        use (``calibration_forgetting``, ``calibration_prior_weight``). Switched
        off with :meth:`configure`, the layer returns the raw predictions as they
        are and keeps its statistics, so that switching it on again has them.
    growth_rates : sequence of float, optional
        The rates g to choose among (one rate fixes it); default the method's :data:`SPREAD_GROWTH_RATES` when
        the library has a spread for the method, else :data:`GROWTH_RATES`.

    The spread is the library's for the predictor's method (:meth:`ProMPLibrary.calibration_spread`), 1
    without it: the true phase's until :meth:`use_spread` says the predictor is fed live.
    Everything else the wrapped predictor has (``library``, ``kernel``,
    ``target_weights``, ...) is reachable on this object too.
    """

    def __init__(self, predictor, growth_rates=None):
        if not predictor.params["calibration"]:
            raise ValueError("wrap a predictor built with calibration=True (make_predictor does)")
        self.predictor = predictor
        self.enabled = True
        self._kernel = CALIBRATION_KERNELS[predictor.kernel]    # the wrapped predictor's kernel
        library = predictor.library
        spread = library.calibration_spread(predictor.method)
        if growth_rates is None:
            growth_rates = GROWTH_RATES if spread is None else SPREAD_GROWTH_RATES[predictor.method]
        self._rates = np.asarray(growth_rates, dtype=float)
        if self._rates.ndim != 1 or not self._rates.size or np.any(self._rates < 0) or not np.all(
                np.isfinite(self._rates)):
            raise ValueError(f"growth_rates must be finite rates >= 0, got {growth_rates!r}")
        # The library's leave-one-demo-out spreads for this method per timing, a row per observed-phase range;
        # without one, 1 (the raw variance). The bands use the last sample's row of the spread of how the
        # predictor is fed, the kept predictions its first (pooled) row.
        ones = np.ones((len(SPREAD_ROW_PHASES), predictor.n_dofs, len(SPREAD_LEADS)))
        self._spreads = {timing: ones if spread is None else library.calibration_spread(
            predictor.method, live=timing == Timing.LIVE) for timing in Timing}
        self.use_spread(Timing.TRUE)
        self._apply_parameters()
        self.reset()

    def __getattr__(self, name):
        if name == "predictor":                                 # not set yet: no wrapped predictor to ask
            raise AttributeError(name)
        return getattr(self.predictor, name)

    @property
    def params(self) -> dict:
        """The parameters in use; ``calibration`` is whether the bands are calibrated now."""
        return {**self.predictor.params, "calibration": self.enabled}

    def configure(self, **params) -> None:
        """Change parameters of the predictor and of the calibration; none changes if one is invalid.

        ``calibration`` switches the layer off (the raw predictions are returned) and on again.
        """
        params = dict(params)
        enabled = validate_parameters(self.method, {"calibration": params.pop("calibration", self.enabled)})
        horizon = self.predictor.params["horizon"]
        self.predictor.configure(**params)                     # the wrapped predictor stays built for calibration
        self.enabled = enabled["calibration"]
        self._apply_parameters()
        if self.predictor.params["horizon"] != horizon:
            self._forget_snapshots()

    def _apply_parameters(self) -> None:
        params = self.predictor.params
        self._forgetting = params["calibration_forgetting"]
        self._prior_weight = params["calibration_prior_weight"]

    def reset(self) -> None:
        """Forget the movement so far: the predictor's state and the calibration's statistics."""
        self.predictor.reset()
        n_dofs = self.predictor.n_dofs
        self._error_sums = np.zeros((len(self._rates), n_dofs))  # N_jd
        self._evidence = np.zeros(1)                             # [W]
        self._scores = np.zeros(len(self._rates))                # prequential log-likelihood per rate
        self._levels = np.ones((len(self._rates), n_dofs))       # a_jd
        self._rate = 0
        self._forget_snapshots()

    def _forget_snapshots(self) -> None:
        horizon, n_dofs = len(self.predictor.horizon_phase), self.predictor.n_dofs
        self._snapshot_phase = np.full(_N_SNAPSHOTS, np.nan)    # a ring; NaN marks an empty slot
        self._snapshot_mean = np.zeros((_N_SNAPSHOTS, horizon, n_dofs))
        self._snapshot_variance = np.ones((_N_SNAPSHOTS, horizon, n_dofs))
        self._next_slot = 0
        self._last_snapshot = -np.inf

    def use_spread(self, timing) -> None:
        """Band with the spread learned as the predictor is fed: ``Timing.TRUE``, the phase known (``update``,
        or fed by time with a fixed duration; the default), or ``Timing.LIVE``, fed by time with the duration
        estimated online (:class:`~.timing.TimedPredictor` says which). From the next sample on."""
        self.spread_timing = Timing(timing)
        self._spread_rows = self._spreads[self.spread_timing]
        self._spread = self._spread_rows[0]

    @property
    def level(self) -> np.ndarray:
        """a_d of the growth rate in use, shape (D,)."""
        return self._levels[self._rate].copy()

    @property
    def growth(self) -> float:
        """The growth rate g in use."""
        return float(self._rates[self._rate])

    def update(self, phase, y) -> Prediction:
        """Feed one observation ``y`` (D,) at ``phase``; the prediction, with calibrated variance when enabled."""
        previous_phase = self.predictor.last_phase
        return self._calibrated(self.predictor.update(phase, y), y, previous_phase)      # checks the sample first

    def update_phases(self, phases, y, time_prior=None) -> Prediction:
        """The library method's update with a phase per primitive (``LibraryPredictor.update_phases``), calibrated
        as :meth:`update` is, at the blend's phase."""
        previous_phase = self.predictor.last_phase
        return self._calibrated(self.predictor.update_phases(phases, y, time_prior), y, previous_phase)

    def _calibrated(self, raw: Prediction, y, previous_phase) -> Prediction:
        phase = raw.observed_phase
        self._spread = self._spread_rows[max(bisect_right(SPREAD_ROW_PHASES, phase) - 1, 0)]
        if previous_phase is not None:
            weight = (phase - previous_phase) / PHASE_UNIT
            self._rate = self._kernel.learn_errors(
                self.predictor.horizon_phase, self._snapshot_phase, self._snapshot_mean, self._snapshot_variance,
                phase, np.asarray(y, dtype=float).reshape(-1), weight, self._rates, self._forgetting ** weight,
                self._prior_weight, self._error_sums, self._evidence, self._scores, self._levels)
        if phase >= FIRST_SNAPSHOT_PHASE and phase - self._last_snapshot >= SNAPSHOT_SPACING * (1.0 - 1e-9):
            self._take_snapshot(raw)
        if not self.enabled:
            return raw
        values = {name: getattr(raw, name) for name in _PREDICTION_FIELDS}
        level, growth = self._levels[self._rate].copy(), float(self._rates[self._rate])
        values["variance"] = np.empty_like(raw.variance)
        self._kernel.calibrate(raw.variance, raw.phase, phase, level, growth, self._spread, values["variance"])
        return CalibratedPrediction(**values, raw=raw, level=level, growth=growth, spread=self._spread)

    def _take_snapshot(self, raw: Prediction) -> None:
        slot = self._next_slot
        self._snapshot_phase[slot] = raw.observed_phase
        self._snapshot_mean[slot] = raw.mean
        self._snapshot_variance[slot] = raw.variance * spread_at(self._spread_rows[0], raw.phase - raw.observed_phase)
        self._next_slot = (slot + 1) % _N_SNAPSHOTS
        self._last_snapshot = raw.observed_phase
