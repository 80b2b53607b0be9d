"""Live timing: the movement's duration estimated online, and its prediction in time.

Live, nobody tells a predictor a movement's phase: only the time since the
movement's first sample. :class:`TimedPredictor` wraps either predictor and adds
``observe(t, y)``, which maps time to phase with an online estimate of the
movement's duration and returns a :class:`TimedPrediction`: the prediction with
the times of its horizon, the estimated duration and its uncertainty, and
``evaluate_time(times)``. ``update(phase, y)`` stays the known-phase mode.

The duration estimators:

* library method: :class:`~.speed_bank.SpeedBank`, recursive, a bank of
  candidate speeds per primitive scored on the movement's shape (see
  :mod:`.speed_bank`); its cost per sample is fixed by the library's size;
* baseline: :class:`SpeedGrid`, Dermy et al. 2017's own time modulation, the
  maximum-likelihood (primitive, duration) over the same candidate grid, every
  observation so far scored under the primitive's marginal at its phase t / T
  (raw values, samples independent, as the baseline's recognition),
  recomputed from scratch at each sample, as the baseline is.

Phase from time: the library method is fed, per primitive n, ``z_nk =
max(z_n(k-1), t_k / T_nk)`` once per sample (the phase may stall while the
estimate grows, it never goes back), with ``T_n = exp(w_n log T_n,own + (1 -
w_n) log T)``: the primitive's own duration estimate as far as the estimate's
posterior weight w_n believes in the primitive, the overall estimate T
otherwise (a primitive the data rule out is not given the time scaling that
makes it fit best). Eq. 10's prior p(X'_n) gains the primitive's log posterior
in the estimate (its time scaling marginalized). Each primitive is fitted and
weighed at its own time scaling, and the blend is in time
(:func:`~.library_method.conditioning.align_in_time`); the prediction's time
map is the blend's, phase ``sum_n d_n z_n`` at ``sum_n d_n / T_n`` per second.

The library method's duration std has, in quadrature, the relative error its demonstrations leave
(learned by leave-one-demo-out at training, :func:`leave_one_out_duration_errors`, stored in the library
as ``duration_errors``): the estimate's posterior narrows with the evidence of a uniform time scaling, the
demonstrations' non-uniform warping does not.

The baseline conditions on every observation anyway, so when its
maximum-likelihood duration changes it is conditioned on the whole history
again, in one call, at the phases ``min(t_i / T, 1)`` of the new duration.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .library import DURATION_ERROR_PHASES, MIN_DURATION, ProMPLibrary
from .parameters import Method, ParameterSpec, merge_validated
from .predictors import BaselinePredictor, Prediction, make_predictor
from .speed_bank import SpeedBank, speed_candidates
from .timed_evaluation import Timing

__all__ = ["TIMING_PARAMETERS", "TIMING_NAMES", "TimedPrediction", "SpeedGrid", "TimedPredictor",
           "make_timed_predictor", "validate_timing_parameters", "split_timing_parameters", "timing_variance",
           "leave_one_out_duration_errors", "with_duration_errors"]

#: Phases of the baseline's primitive marginals tabulated for its time-modulation likelihood.
MARGINAL_TABLE_SIZE = 2001
#: Fractions of each left-out demo's time at which its duration estimate is taken.
DURATION_ERROR_STOPS = np.arange(0.02, 0.981, 0.02)
#: Fewest estimates near a phase of :data:`DURATION_ERROR_PHASES` for it to have its own error (else the
#: nearest phases' with enough, interpolated).
DURATION_ERROR_LEAST = 10

TIMING_PARAMETERS = (
    ParameterSpec("duration", 0.0, 0.0, 86400.0,
                  "movement duration in seconds that maps time to phase; 0 estimates it online"),
    ParameterSpec("speed_min", 0.5, 0.05, 1.0,
                  "slowest speed considered, relative to each primitive's mean demonstration duration "
                  "(the longest duration hypothesis is its duration / speed_min)"),
    ParameterSpec("speed_max", 2.0, 1.0, 20.0,
                  "fastest speed considered, relative to each primitive's mean demonstration duration"),
    ParameterSpec("speed_candidates", 15, 3, 201,
                  "candidate speeds per primitive, log-spaced over [speed_min, speed_max]", integer=True),
    ParameterSpec("speed_prior_std", 0.15, 1e-3, 10.0,
                  "standard deviation of the prior on the log speed added (in quadrature) to each "
                  "primitive's relative duration spread in the library"),
    ParameterSpec("timing_noise", 0.02, 1e-4, 10.0,
                  "prior standard deviation of a sample about a primitive's affine fit, as a fraction of "
                  "each DoF's range (library method's duration estimate)"),
    ParameterSpec("timing_evidence", 20.0, 0.1, 1e5,
                  "independent samples a movement of the library's mean duration counts as in the library "
                  "method's duration estimate (samples along a smooth curve are not independent)"),
    ParameterSpec("timing_memory", 0.3, 0.0, 1e3,
                  "time constant over which the library method's duration estimate forgets old samples, as a "
                  "multiple of the library's mean duration (0: it never forgets)"),
    ParameterSpec("timing_interval", 0.005, 0.0, 0.1,
                  "least time between samples the library method's duration estimate scores, as a "
                  "fraction of the library's mean duration (0: every sample)"),
)
_TIMING_SPECS = {spec.name: spec for spec in TIMING_PARAMETERS}
TIMING_NAMES = tuple(_TIMING_SPECS)


def validate_timing_parameters(values: Mapping, current: Mapping | None = None) -> dict:
    """Merge ``values`` into ``current`` (default: the defaults) after checking every one."""
    merged = merge_validated(_TIMING_SPECS, values, current,
                             f"unknown timing parameter '{{name}}' (known: {', '.join(TIMING_NAMES)})")
    if merged["speed_min"] >= merged["speed_max"]:
        raise ValueError(f"parameter 'speed_min' ({merged['speed_min']:g}) must be below 'speed_max' "
                         f"({merged['speed_max']:g})")
    if 0.0 < merged["duration"] < MIN_DURATION:
        raise ValueError(f"parameter 'duration' ({merged['duration']:g}) must be 0 (estimate it) or at least "
                         f"{MIN_DURATION:g} s, the shortest duration a library holds")
    return merged


def split_timing_parameters(params: Mapping) -> tuple[dict, dict]:
    """``params`` as (timing parameters, predictor parameters)."""
    timing = {k: v for k, v in params.items() if k in _TIMING_SPECS}
    return timing, {k: v for k, v in params.items() if k not in _TIMING_SPECS}


# ------------------------------------------------------------ the learned duration error
def duration_error_at(errors, phase: float) -> float:
    """The learned relative duration error ``errors`` (at the evenly spaced :data:`DURATION_ERROR_PHASES`, from 0
    to 1) at ``phase``, linear between them, the end values outside."""
    position = phase * (len(errors) - 1)
    if position <= 0.0:
        return errors[0]
    below = int(position)
    if below >= len(errors) - 1:
        return errors[-1]
    return errors[below] + (position - below) * (errors[below + 1] - errors[below])


def duration_error_of(key, error, std) -> np.ndarray:
    """The relative error c (len(DURATION_ERROR_PHASES),) that makes the duration's z RMS 1 at each phase.

    ``key`` (P,): the phase t / T at which each estimate T was made; ``error`` (P,): (T - T_true) / T;
    ``std`` (P,): its reported std / T. At each phase, over the estimates within half a phase spacing, c >= 0
    solves mean(error^2 / (std^2 + c^2)) = 1 (0 if the std alone gives a z RMS at most 1); a phase with fewer
    than :data:`DURATION_ERROR_LEAST` estimates takes the interpolation of those with enough (all 0 if none).
    """
    key, error, std = (np.asarray(a, dtype=float).reshape(-1) for a in (key, error, std))
    half = (DURATION_ERROR_PHASES[1] - DURATION_ERROR_PHASES[0]) / 2
    errors = np.full(len(DURATION_ERROR_PHASES), np.nan)
    for i, phase in enumerate(DURATION_ERROR_PHASES):
        near = np.abs(key - phase) <= half
        if near.sum() >= DURATION_ERROR_LEAST:
            errors[i] = _z_floor(error[near] ** 2, std[near] ** 2)
    known = np.isfinite(errors)
    if not known.any():
        return np.zeros(len(DURATION_ERROR_PHASES))
    return np.interp(DURATION_ERROR_PHASES, DURATION_ERROR_PHASES[known], errors[known])


def _z_floor(squared_errors, variances) -> float:
    """c >= 0 with mean(squared_errors / (variances + c^2)) = 1, by bisection (0 if it is at most 1 at c = 0)."""
    def z2(c):
        return np.mean(squared_errors / np.maximum(variances + c * c, 1e-300))
    if z2(0.0) <= 1.0:
        return 0.0
    low, high = 0.0, math.sqrt(np.mean(squared_errors))           # z2(high) <= 1
    for _ in range(60):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if z2(middle) > 1.0 else (low, middle)
    return high


def leave_one_out_duration_errors(demos, timestamps, n_basis: int = 25, dof_names=None, **params) -> np.ndarray:
    """The library method's relative duration error (len(DURATION_ERROR_PHASES),) beyond its estimate's std,
    learned by leave-one-demo-out: for every demo of every primitive with at least 3 demos, the library is trained
    without it and the demo fed by its stamps through :class:`TimedPredictor` (the library method, ``params``);
    at each of :data:`DURATION_ERROR_STOPS` of its time, the estimated duration T, its std and the phase t / T of
    the estimate (:func:`duration_error_of`). All 0 without a primitive of 3 timed demos."""
    keys, errors, stds = [], [], []
    for name, group in demos.items():
        if len(group) < 3 or timestamps is None or name not in timestamps:
            continue
        for i in range(len(group)):
            kept = {**demos, name: [d for j, d in enumerate(group) if j != i]}
            stamps = {**timestamps, name: [t for j, t in enumerate(timestamps[name]) if j != i]}
            library = ProMPLibrary.train(kept, n_basis=n_basis, timestamps=stamps, dof_names=dof_names)
            predictor = make_timed_predictor(Method.LIBRARY, library, **params)
            values = np.asarray(group[i], dtype=float).reshape(len(group[i]), -1)
            times = np.asarray(timestamps[name][i], dtype=float)
            times = times - times[0]
            stops = {int(k) for k in np.searchsorted(times / times[-1], DURATION_ERROR_STOPS) if k < len(times) - 1}
            for k in range(max(stops) + 1):
                prediction = predictor.observe(times[k], values[k])
                if k in stops:
                    keys.append(times[k] / predictor.estimator.estimate()[0])
                    errors.append(1.0 - times[-1] / prediction.duration)
                    stds.append(prediction.duration_std / prediction.duration)
    return duration_error_of(keys, errors, stds)


def with_duration_errors(library: ProMPLibrary, demos, timestamps, **params) -> ProMPLibrary:
    """``library`` with the :func:`leave_one_out_duration_errors` of the ``demos`` (and ``timestamps``) it was
    trained on; ``library`` itself without stamps (nothing to learn)."""
    if timestamps is None:
        return library
    errors = leave_one_out_duration_errors(demos, timestamps, n_basis=library.basis.n_basis,
                                           dof_names=library.dof_names, **params)
    return library.replaced(duration_errors=errors)


# ------------------------------------------------------------------- prediction
@dataclass
class TimedPrediction(Prediction):
    """A :class:`Prediction` placed in time.

    The fields are those of the wrapped prediction (:class:`Prediction`, ``mean``
    on the phase grid ``phase``), but for ``variance``, which adds the timing's
    own uncertainty: ahead of the last observation, a phase z is reached at a
    time uncertain by the duration's std, so its value is uncertain by
    ``(dmu/dz * sigma_z)^2`` with ``sigma_z = (t - t_k) * phase_rate^2 * duration_std``
    (first order; :meth:`evaluate_time` adds the same, :meth:`evaluate` does
    not: it is the wrapped prediction's, at known phases). In addition:

    Attributes
    ----------
    time : ndarray, shape (T,)
        Seconds since the movement's first sample of each horizon phase.
    duration, duration_std : float
        Estimated total duration of the movement and its standard deviation, s
        (``duration_std`` is 0 when the duration is fixed; the library method's has the library's
        learned duration error (:func:`leave_one_out_duration_errors`) in quadrature).
    observed_time : float
        Time of the last observation, s.
    phase_rate : float
        Phase per second ahead of the last observation (1 / the current duration estimate; the library
        method with a duration per primitive: sum_n d_n / T_n, the rate of its blend's phase).
    speed : float
        Estimated speed relative to the demonstrations (1 = as the library's primitives).
    source : Prediction
        The wrapped predictor's own prediction; :meth:`evaluate` is its.
    """

    time: np.ndarray | None = None
    duration: float = 0.0
    duration_std: float = 0.0
    observed_time: float = 0.0
    phase_rate: float = 0.0
    speed: float = 1.0
    source: Prediction | None = None

    def evaluate(self, phase) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance (each (T, D)) at arbitrary phases, as the wrapped prediction gives them."""
        return self.source.evaluate(phase)

    def phase_at(self, times) -> np.ndarray:
        """Phase (len(times),) of each time >= 0 under this prediction's time map.

        Up to the last observation, the phases the samples were given (linear from
        0); after it, ``phase_rate`` per second; past the predicted end, the end
        (phase 1, or the last observation's phase if it is already beyond 1).
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        if np.any(~np.isfinite(times)) or np.any(times < 0):
            raise ValueError("times must be finite and >= 0")
        t_k, z_k = self.observed_time, self.observed_phase
        past = times * (z_k / t_k) if t_k > 0 else np.full(times.shape, z_k)
        phase = np.where(times <= t_k, past, z_k + (times - t_k) * self.phase_rate)
        return np.minimum(phase, max(1.0, z_k))

    def evaluate_time(self, times) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance (each (len(times), D)) at times >= 0 (s since the movement's start).

        The variance includes the timing's (see the class description).
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        phase = self.phase_at(times)
        mean, variance = self.evaluate(phase)
        return mean, variance + self.timing_variance(times, phase)

    def timing_variance(self, times, phase) -> np.ndarray:
        """The variance (len(times), D) the duration's uncertainty adds at ``times`` reached at ``phase``."""
        phase = np.asarray(phase, dtype=float).reshape(-1)
        _, slope = basis_and_slope(self.basis, np.minimum(phase, 1.0))
        return timing_variance(slope, self.weight_mean, self.observed_time, self.phase_rate, self.duration_std,
                               np.asarray(times, dtype=float).reshape(-1))


def timing_variance(slope, weight_mean, observed_time, phase_rate, duration_std, times) -> np.ndarray:
    """``(dmu/dz * sigma_z)^2`` (len(times), D) of the weights (D, M) with the basis slope rows (len(times), M),
    sigma_z = (t - t_k) phase_rate^2 duration_std after the last observation t_k, else 0."""
    sigma = np.maximum(times - observed_time, 0.0)
    sigma *= phase_rate ** 2 * duration_std
    variance = slope @ weight_mean.T
    variance *= sigma[:, None]
    return np.square(variance, out=variance)


def _times_of(phase_grid, observed_time, observed_phase, phase_rate) -> np.ndarray:
    """Time of each phase of the horizon: the inverse of :meth:`TimedPrediction.phase_at` below phase 1."""
    times = observed_time + (phase_grid - observed_phase) / phase_rate
    if observed_phase > 0:
        behind = phase_grid < observed_phase
        times[behind] = phase_grid[behind] * (observed_time / observed_phase)
    return times


def basis_and_slope(basis, phase) -> tuple[np.ndarray, np.ndarray]:
    """The basis Psi(z) and its derivative dPsi/dz at phases (P,), each (P, M).

    For normalized Gaussians psi_m = e_m / sum e: dpsi_m/dz = psi_m (q_m - sum_j psi_j q_j),
    q_m = -(z - c_m) / h.
    """
    psi = basis(phase)
    q = -(np.asarray(phase, dtype=float).reshape(-1, 1) - basis.centers) / basis.variance
    return psi, psi * (q - np.sum(psi * q, axis=1, keepdims=True))


# ----------------------------------------------------------- the baseline's grid
class GridStep(NamedTuple):
    """A sample's log-likelihoods (N, K) and their maximum (n, k), before :meth:`SpeedGrid.commit` takes them."""

    log_likelihood: np.ndarray
    best: tuple


class SpeedGrid:
    """Dermy et al. 2017's time modulation for the baseline: maximum likelihood over the candidate grid.

    Every observation so far is scored under each primitive's marginal
    N(Psi(z) mu_n, Psi(z) Sigma_n Psi(z)^T + Sigma_y) at z = min(t / T_nk, 1),
    samples independent, from scratch at each sample (its cost grows with the
    samples seen, as the baseline's own). The marginals are tabulated on
    :data:`MARGINAL_TABLE_SIZE` phases and interpolated linearly.
    """

    def __init__(self, library: ProMPLibrary, params: Mapping, observation_variance: np.ndarray):
        self.library = library
        psi = library.basis(np.linspace(0.0, 1.0, MARGINAL_TABLE_SIZE))
        self._table_mean = np.einsum("tm,ndm->ntd", psi, library.stacked_means())                # (N, P, D)
        self._weight_variance = np.einsum("tm,ndml,tl->ntd", psi, library.stacked_block_covariances(), psi)
        self._mean_durations = library.durations()[0]
        self.configure(params, observation_variance)
        self.reset()

    def configure(self, params: Mapping, observation_variance: np.ndarray) -> None:
        """Take new timing parameters and the baseline's observation noise variance (D,)."""
        self.speeds = speed_candidates(params)
        self.candidate_durations = self._mean_durations[:, None] / self.speeds[None, :]
        self._table_variance = self._weight_variance + observation_variance

    @property
    def n_hypotheses(self) -> int:
        """Candidate (primitive, duration) pairs, N K."""
        return self.candidate_durations.size

    def reset(self) -> None:
        """Forget the movement."""
        self._times = np.empty(64)
        self._values = np.empty((64, self.library.n_dofs))
        self.n_observations = 0
        self.best = None                                   # (n, k) of the maximum likelihood
        self.log_likelihood = np.zeros(self.candidate_durations.shape)

    def propose(self, t: float, y: np.ndarray) -> GridStep:
        """The likelihoods with the sample ``y`` (D,) at ``t`` s added, not yet taken (:meth:`commit`)."""
        k = self.n_observations
        if k == len(self._times):
            self._times = np.concatenate([self._times, np.empty(k)])
            self._values = np.concatenate([self._values, np.empty((k, self.library.n_dofs))])
        self._times[k], self._values[k] = t, y           # beyond the history until committed
        times, values = self._times[:k + 1], self._values[:k + 1]
        position = np.minimum(times[None, None, :] / self.candidate_durations[:, :, None], 1.0)
        position *= MARGINAL_TABLE_SIZE - 1                                                # (N, K, k)
        lower = np.minimum(position.astype(np.intp), MARGINAL_TABLE_SIZE - 2)
        upper = (position - lower)[..., None]
        rows = np.arange(len(self.library))[:, None, None]
        mean = self._table_mean[rows, lower] * (1 - upper) + self._table_mean[rows, lower + 1] * upper
        variance = (self._table_variance[rows, lower] * (1 - upper)
                    + self._table_variance[rows, lower + 1] * upper)
        log_likelihood = -0.5 * (np.log(variance) + (values - mean) ** 2 / variance).sum(axis=(2, 3))
        best = np.unravel_index(int(np.argmax(log_likelihood)), log_likelihood.shape)
        return GridStep(log_likelihood, (int(best[0]), int(best[1])))

    def commit(self, step: GridStep) -> None:
        """Take the proposed step: its sample joins the history."""
        self.log_likelihood, self.best = step
        self.n_observations += 1

    def observe(self, t: float, y: np.ndarray) -> bool:
        """Add the sample and recompute the likelihood of every candidate from all samples; True."""
        self.commit(self.propose(t, y))
        return True

    def estimate(self, step: GridStep | None = None) -> tuple[float, float, float]:
        """(maximum-likelihood duration, 0, its speed) now, or after ``step``; the prior's before any sample."""
        best = self.best if step is None else step.best
        if best is None:
            return float(self.library.duration), 0.0, 1.0
        n, k = best
        return float(self.candidate_durations[n, k]), 0.0, float(self.speeds[k])

    @property
    def history(self) -> tuple[np.ndarray, np.ndarray]:
        """Times (k,) and values (k, D) observed so far."""
        return self._times[:self.n_observations], self._values[:self.n_observations]


# ------------------------------------------------------------------ the layer
class LibraryFeed(NamedTuple):
    """How the library method is fed between two scored samples of its duration estimate."""

    duration: float                       # the estimate, s
    std: float
    speed: float
    durations: np.ndarray                 # each primitive's, T_n (N,)
    rate: float                           # 1 / T_0: the phase rate when every T_n is the same
    inverse_durations: np.ndarray | None  # 1 / T_n (N,), None when every T_n is the same
    time_prior: np.ndarray | None         # Eq. 10's log prior of each primitive's time scaling (N,)
    own: bool                             # the wrapped predictor takes a phase per primitive


class TimedPredictor:
    """Either predictor fed by time: ``observe(t, y)`` next to the known-phase ``update(phase, y)``.

    Parameters
    ----------
    predictor : LibraryPredictor or BaselinePredictor (or a wrapper with their
        ``update``/``reset``/``configure``, ``method``, ``library``, ``horizon_phase``)
    **timing : the parameters of :data:`TIMING_PARAMETERS`; ``duration > 0`` fixes
        the duration (the phase is t / duration), 0 estimates it.

    Everything else the wrapped predictor has is reachable on this object too.
    """

    #: The library method: each primitive at its own estimated duration (``update_phases``); False: every
    #: primitive at the estimate's mean duration (one phase).
    per_primitive = True

    def __init__(self, predictor, **timing):
        self.predictor = predictor
        self.timing = validate_timing_parameters(timing)
        library = predictor.library
        if predictor.method == Method.LIBRARY:
            self.estimator = SpeedBank(library, self.timing, kernel=predictor.kernel)
        else:
            self.estimator = SpeedGrid(library, self.timing, self._observation_variance())
        self._slope_grid = None
        self._library_method = predictor.method == Method.LIBRARY
        # the library method's duration error learned by leave-one-demo-out (None: the estimate's std alone)
        errors = library.duration_errors if self._library_method else None
        self._duration_errors = None if errors is None else tuple(float(e) for e in errors)
        self._value_shape = (library.n_dofs,)
        self.reset()

    def __getattr__(self, name):
        return getattr(self.predictor, name)

    @property
    def params(self) -> dict:
        """The wrapped predictor's parameters and the timing parameters."""
        return {**self.predictor.params, **self.timing}

    def configure(self, **params) -> None:
        """Change predictor and timing parameters; all are checked first, and none changes if one is invalid."""
        timing, others = split_timing_parameters(params)
        merged = validate_timing_parameters(timing, self.timing)
        self.predictor.configure(**others)
        self.timing = merged
        self._feed = None
        if self._mode is not None:
            self._tell_spread()
        if self.predictor.method == Method.LIBRARY:
            self.estimator.configure(merged)
        else:
            self.estimator.configure(merged, self._observation_variance())

    def _observation_variance(self) -> np.ndarray:
        """The baseline's observation noise variance per DoF, as it computes it."""
        return (self.predictor.params["observation_noise"] * self.library.data_scale()) ** 2

    def reset(self) -> None:
        """Forget the movement so far: the next sample starts a new one."""
        self.predictor.reset()
        self.estimator.reset()
        self.last_time = None
        self._phase = None
        self._fed_duration = None        # the baseline's duration its history was fed with
        self._feed = None                # the library method's LibraryFeed, kept until the estimate changes
        self._mode = None

    def update(self, phase, y) -> Prediction:
        """The known-phase mode: feed ``y`` at ``phase`` to the wrapped predictor (its own prediction)."""
        self._enter("update")
        return self.predictor.update(phase, y)

    def _enter(self, mode: str) -> None:
        if self._mode != mode:
            if self._mode is not None:
                raise ValueError(f"this movement is fed by {self._mode}(); call reset() before {mode}()")
            self._mode = mode
            self._tell_spread()

    def _tell_spread(self) -> None:
        """Tell a calibration layer under this one how it is fed, for its bands' spread: live when observe()
        estimates the duration, the true phase when update() gives it or the duration is fixed."""
        use_spread = getattr(self.predictor, "use_spread", None)
        if use_spread is not None:
            live = self._mode == "observe" and self.timing["duration"] == 0
            use_spread(Timing.LIVE if live else Timing.TRUE)

    def observe(self, t, y) -> TimedPrediction:
        """Feed ``y`` (D,) observed ``t`` s after the movement's first sample; the prediction in time."""
        t = _check_time(t, self.last_time)
        y = np.asarray(y, dtype=float).reshape(-1)
        if y.shape != self._value_shape:
            raise ValueError(f"observation has {y.size} values, the library has {self.library.n_dofs} DoFs "
                             f"({', '.join(self.library.dof_names)})")
        self._enter("observe")
        fixed = self.timing["duration"]
        if self._library_method:
            prediction, duration, std, speed, rate = self._observe_library(t, y, fixed)
        else:
            prediction, duration, std, speed = self._observe_baseline(t, y, fixed)
            rate = 1.0 / duration
        errors = self._duration_errors
        error = 0.0 if errors is None or fixed > 0 else duration_error_at(errors, t / duration)
        self.last_time = t
        return self._timed(prediction, t, rate, std, speed, error)

    def _observe_library(self, t, y, fixed):
        step = None if fixed > 0 else self.estimator.propose(t, y)
        # the feed changes only when the estimate scores a sample (or the parameters change)
        feed = self._feed if step is None and self._feed is not None else self._new_feed(step, fixed)
        phases = t / feed.durations if self._phase is None else np.maximum(self._phase, t / feed.durations)
        if feed.own:                                    # a sample it refuses raises: nothing changed
            prediction = self.predictor.update_phases(phases, y, feed.time_prior)
        else:
            prediction = self.predictor.update(phases[0], y)
        self.estimator.commit(step)
        self._phase = phases
        self._feed = feed
        # the blend's phase sum_n d_n z_n runs at sum_n d_n / T_n
        rate = feed.rate if feed.inverse_durations is None else float(prediction.contributions @ feed.inverse_durations)
        return prediction, feed.duration, feed.std, feed.speed, rate

    def _new_feed(self, step, fixed) -> LibraryFeed:
        """What the library method is fed with the estimate after ``step`` (None: the current one)."""
        own = hasattr(self.predictor, "update_phases")         # the library method, calibrated or not
        if fixed > 0:
            duration, std, speed = fixed, 0.0, float(self.library.duration / fixed)
        else:
            duration, std, speed = self.estimator.estimate(step)
        per_primitive = fixed == 0 and own and self.per_primitive
        if per_primitive:
            durations = self._primitive_durations(step, duration)
        else:
            durations = np.full(len(self.library), duration)
        uniform = bool((durations == durations[0]).all())
        return LibraryFeed(duration, std, speed, durations, 1.0 / durations[0],
                           None if uniform else 1.0 / durations,
                           self._time_prior(step) if per_primitive else None, own)

    def _primitive_durations(self, step, duration) -> np.ndarray:
        """The duration each primitive is fed at (N,): its own estimate T_n as far as the estimate believes in
        it, the overall one T otherwise, exp(w_n log T_n + (1 - w_n) log T), w_n its posterior weight."""
        weights = self.estimator.primitive_weights(step)
        return np.exp(weights * np.log(self.estimator.primitive_durations(step)) + (1.0 - weights) * math.log(duration))

    def _time_prior(self, step) -> np.ndarray:
        """The log prior of each primitive's time scaling for Eq. 10 (N,): its log posterior in the estimate."""
        return self.estimator.time_prior(step)

    def _observe_baseline(self, t, y, fixed):
        step = self.estimator.propose(t, y)
        if fixed > 0:
            duration, std, speed = fixed, 0.0, float(self.library.duration / fixed)
        else:
            duration, std, speed = self.estimator.estimate(step)
        phase = min(t / duration, 1.0)
        if duration == self._fed_duration:
            prediction = self.predictor.update(phase, y)    # a sample it refuses raises here: nothing changed
        else:                                               # the history again, at the new phases
            prediction = self._feed_history(duration, t, y)
        self.estimator.commit(step)
        self._phase = phase
        return prediction, duration, std, speed

    def _feed_history(self, duration, t, y) -> Prediction:
        """The baseline conditioned on the history and ``y`` at ``t`` at the phases of ``duration``.

        In one call (:meth:`BaselinePredictor.condition_history`) when the wrapped predictor is the baseline
        itself; a wrapper (the calibration layer) is reset and fed sample by sample, and if that fails, fed
        its history again at the phases it had.
        """
        times, values = self.estimator.history
        times, values = np.append(times, t), np.vstack([values, y[None, :]])
        if isinstance(self.predictor, BaselinePredictor):
            prediction = self.predictor.condition_history(np.minimum(times / duration, 1.0), values)
        else:
            try:
                prediction = self._feed_samples(times, values, duration)
            except Exception:
                self._feed_samples(times[:-1], values[:-1], self._fed_duration)
                raise
        self._fed_duration = duration
        return prediction

    def _feed_samples(self, times, values, duration):
        """Reset the wrapped predictor and feed it ``values`` at ``times`` / ``duration``; the last prediction."""
        self.predictor.reset()
        prediction = None
        if duration is not None:
            for time, value in zip(times, values):
                prediction = self.predictor.update(min(time / duration, 1.0), value)
        return prediction

    def _horizon_slope(self, phase) -> np.ndarray:
        """The basis slope rows on the horizon grid ``phase``, kept while the grid stays the same."""
        if phase is not self._slope_grid:                  # the predictor's grid, the same array until reconfigured
            self._slope_grid = phase
            self._slope_rows = basis_and_slope(self.library.basis, np.minimum(phase, 1.0))[1]
        return self._slope_rows

    def _timed(self, prediction: Prediction, t: float, rate: float, std: float, speed: float,
               error: float = 0.0) -> TimedPrediction:
        phase = prediction.observed_phase
        times = _times_of(prediction.phase, t, phase, rate)
        fields = prediction.__dict__
        fields = {name: fields[name] for name in _PREDICTION_FIELDS}
        total = max(t, t + (1.0 - phase) / rate)
        if error > 0:                                      # the learned error in quadrature, relative to the total
            std = math.hypot(std, error * total)
        if std > 0:
            variance = timing_variance(self._horizon_slope(prediction.phase), prediction.weight_mean, t, rate, std,
                                       times)
            fields["variance"] = np.add(variance, prediction.variance, out=variance)
        return TimedPrediction(**fields, time=times, duration=total, duration_std=std, observed_time=t,
                               phase_rate=rate, speed=speed, source=prediction)


_PREDICTION_FIELDS = tuple(Prediction.__dataclass_fields__)


def _check_time(t, last) -> float:
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise ValueError(f"time must be a number, got {t!r}") from None
    if not math.isfinite(t) or t < 0:
        raise ValueError(f"time must be finite and >= 0 s since the movement's first sample, got {t}")
    if last is not None and t < last:
        raise ValueError(f"time went backwards: {t:.6g} s after {last:.6g} s (call reset() to start a new movement)")
    return t


def make_timed_predictor(method: str, library: ProMPLibrary, kernel: str | None = None, **params) -> TimedPredictor:
    """:func:`make_predictor` wrapped in a :class:`TimedPredictor`; ``params`` may hold timing parameters too."""
    timing, others = split_timing_parameters(params)
    return TimedPredictor(make_predictor(method, library, kernel=kernel, **others), **timing)

