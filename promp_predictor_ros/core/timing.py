"""Live timing: the movement's duration estimated online, and its prediction in time.

Live, nobody tells a predictor a movement's phase: only the time since the
movement's first sample. :class:`TimedPredictor` wraps either predictor and adds
``observe(t, y)``, which maps time to phase with an online estimate of the
movement's duration and returns a :class:`TimedPrediction`: the prediction with
the times of its horizon, the estimated duration and its uncertainty, and
``evaluate_time(times)``.

The duration estimators:

* :class:`SpeedBank` (library method), recursive: per primitive n a bank of K
  candidate durations ``T_nk = D_n / s_k``, the speeds ``s_k`` log-spaced over
  ``[speed_min, speed_max]`` around the primitive's mean demonstration duration
  D_n, each scored by how well the primitive's mean, replayed at that duration,
  fits the observed samples **after its best affine map per DoF**
  (``y ~ a mu_n(t / T_nk) + b``, a and b with weak Gaussian priors around 1 and
  0), so that a scaled or shifted movement is scored on its shape. Each
  hypothesis keeps the sufficient statistics of its affine fit (sums of w m,
  w m^2, w m y per DoF), so a sample costs the same however many came before,
  and no sample is ever re-fed. Samples are scored at most every
  ``timing_interval`` of the library's mean duration, each weighted by the time
  it covers, so the cost and the evidence per second do not depend on the
  sample rate. The evidence of a hypothesis is the Student-t marginal
  likelihood of its affine fit with unknown noise: per DoF,
  ``-(nu0 + W)/2 log(nu0 s0^2 + SSE) - 1/2 log det`` of the fit's normal
  matrix (the Occam factor of a and b), ``W`` the total weight, ``s0`` the
  prior noise (``timing_noise`` of each DoF's range) with ``nu0`` =
  :data:`NOISE_PRIOR_WEIGHT` pseudo-samples. The prior on log s_k is Gaussian
  with the primitive's duration spread (``duration_std / duration``, combined
  with ``speed_prior_std``); primitives are a priori equally likely. The
  duration estimate is the posterior mean over primitives of each primitive's
  best duration (its posterior mean of log s, refined to the vertex of the
  log-posterior's parabola when the posterior is sharper than the grid).
* :class:`SpeedGrid` (baseline), Dermy et al. 2017's own time modulation: the
  maximum-likelihood (primitive, duration) over the same candidate grid, every
  observation so far scored under the primitive's marginal at its phase t / T
  (raw values, samples independent, as the baseline's recognition), recomputed
  from scratch at each sample, as the baseline is.

Phase from time: the library method is fed ``z_k = max(z_{k-1}, t_k / T_k)``
(the phase may stall while the estimate grows, it never goes back), once per
sample. The baseline conditions on every observation anyway, so when its
maximum-likelihood duration changes it is reset and fed the history again at
the phases ``min(t_i / T, 1)`` of the new duration.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.special import logsumexp

from .library import ProMPLibrary
from .parameters import PARAMETERS, Method, ParameterSpec
from .predictors import Prediction, make_predictor

__all__ = ["TIMING_PARAMETERS", "TimedPrediction", "SpeedBank", "SpeedGrid", "TimedPredictor",
           "make_timed_predictor", "validate_timing_parameters", "split_timing_parameters"]

#: Pseudo-samples of the noise prior of the bank's shape likelihood (nu0): how much its
#: ``timing_noise`` counts against the residuals of the observed samples.
NOISE_PRIOR_WEIGHT = 4.0
#: Prior standard deviation of the bank's affine map: the scale a around 1, and the shift b around
#: 0 as a fraction of each DoF's range.
AFFINE_SCALE_PRIOR_STD = 0.2
AFFINE_SHIFT_PRIOR_STD = 1.0
#: Offsets at which each candidate duration's likelihood is evaluated across its cell of the grid.
SUBSTEPS = 5
#: Phases of the baseline's primitive marginals tabulated for its time-modulation likelihood.
MARGINAL_TABLE_SIZE = 2001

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
    ParameterSpec("speed_prior_std", 0.1, 1e-3, 10.0,
                  "standard deviation of the prior on the log speed added (in quadrature) to each "
                  "primitive's relative duration spread in the library"),
    ParameterSpec("timing_noise", 0.02, 1e-4, 10.0,
                  "prior standard deviation of a sample about a primitive's affine fit, as a fraction of "
                  "each DoF's range (library method's duration estimate)"),
    ParameterSpec("timing_evidence", 20.0, 0.1, 1e5,
                  "independent samples a movement of the library's mean duration counts as in the library "
                  "method's duration estimate (samples along a smooth curve are not independent)"),
    ParameterSpec("timing_interval", 0.005, 0.0, 0.1,
                  "least time between samples the library method's duration estimate scores, as a "
                  "fraction of the library's mean duration (0: every sample)"),
)
_TIMING_SPECS = {spec.name: spec for spec in TIMING_PARAMETERS}
TIMING_NAMES = tuple(_TIMING_SPECS)


def validate_timing_parameters(values: Mapping, current: Mapping | None = None) -> dict:
    """Merge ``values`` into ``current`` (default: the defaults) after checking every one."""
    merged = dict(current) if current is not None else {s.name: s.default for s in TIMING_PARAMETERS}
    for name, value in values.items():
        if name not in _TIMING_SPECS:
            raise ValueError(f"unknown timing parameter '{name}' (known: {', '.join(TIMING_NAMES)})")
        merged[name] = _TIMING_SPECS[name].validate(value)
    if merged["speed_min"] >= merged["speed_max"]:
        raise ValueError(f"parameter 'speed_min' ({merged['speed_min']:g}) must be below 'speed_max' "
                         f"({merged['speed_max']:g})")
    return merged


def split_timing_parameters(params: Mapping) -> tuple[dict, dict]:
    """``params`` as (timing parameters, predictor parameters)."""
    timing = {k: v for k, v in params.items() if k in _TIMING_SPECS}
    return timing, {k: v for k, v in params.items() if k not in _TIMING_SPECS}


# ------------------------------------------------------------------- prediction
@dataclass
class TimedPrediction(Prediction):
    """A :class:`Prediction` placed in time.

    The fields of the wrapped prediction are those of :class:`Prediction` (``mean``
    and ``variance`` on the phase grid ``phase``); in addition:

    Attributes
    ----------
    time : ndarray, shape (T,)
        Seconds since the movement's first sample of each horizon phase.
    duration, duration_std : float
        Estimated total duration of the movement and its standard deviation, s
        (``duration_std`` is 0 when the duration is fixed).
    observed_time : float
        Time of the last observation, s.
    phase_rate : float
        Phase per second ahead of the last observation (1 / the current duration estimate).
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
        """Mean and variance (each (len(times), D)) at times >= 0 (s since the movement's start)."""
        return self.evaluate(self.phase_at(times))


def _times_of(phase_grid, observed_time, observed_phase, phase_rate) -> np.ndarray:
    """Time of each phase of the horizon: the inverse of :meth:`TimedPrediction.phase_at` below phase 1."""
    ahead = observed_time + (phase_grid - observed_phase) / phase_rate
    if observed_phase > 0:
        behind = phase_grid * (observed_time / observed_phase)
    else:
        behind = np.zeros_like(phase_grid)
    return np.where(phase_grid >= observed_phase, ahead, behind)


# -------------------------------------------------------- the candidate speeds
def speed_candidates(params: Mapping) -> np.ndarray:
    """The K candidate speeds s_k, log-spaced over [speed_min, speed_max] (1 among them for odd K)."""
    return np.geomspace(params["speed_min"], params["speed_max"], params["speed_candidates"])


def log_speed_prior(library: ProMPLibrary, log_speeds: np.ndarray, prior_std: float) -> np.ndarray:
    """log p(n, s) on a grid of log speeds (L,): primitives equally likely, log s ~ N(0, spread_n^2), (N, L).

    ``spread_n^2 = (std_n / D_n)^2 + prior_std^2``, the primitive's relative duration spread in the library
    and ``speed_prior_std`` in quadrature.
    """
    durations, stds = library.durations()
    spread = np.sqrt((stds / durations) ** 2 + prior_std ** 2)[:, None]
    log_prior = -0.5 * (log_speeds[None, :] / spread) ** 2
    log_prior -= logsumexp(log_prior, axis=1, keepdims=True)
    return log_prior - math.log(len(library))


def summarize_posterior(log_posterior: np.ndarray, log_speeds: np.ndarray, durations: np.ndarray,
                        spacing: float) -> tuple[float, float, float, np.ndarray]:
    """(duration, its std, speed, each primitive's weight (N,)) from log p(n, s | data) on a grid (N, L).

    Primitive n's duration is D_n exp(-E[log s | n]); the total is their mean
    over the primitives' posterior weights, its variance the weighted spread of
    the primitives' durations plus each one's own (the variance of log s given
    n, at least that of the grid's spacing, times its duration squared).
    """
    primitive_log = logsumexp(log_posterior, axis=1)
    weights = np.exp(primitive_log - logsumexp(primitive_log))
    within = np.exp(log_posterior - primitive_log[:, None])                    # p(s | n)
    mean_log = within @ log_speeds
    var_log = np.maximum(within @ log_speeds ** 2 - mean_log ** 2, spacing ** 2 / 12.0)
    primitive_durations = durations * np.exp(-mean_log)
    duration = float(weights @ primitive_durations)
    variance = weights @ (primitive_durations ** 2 * var_log + (primitive_durations - duration) ** 2)
    speed = float(weights @ np.exp(mean_log))
    return duration, float(math.sqrt(max(variance, 0.0))), speed, weights


class _BankSums(NamedTuple):
    """The bank's sufficient statistics, weighted sums over the scored samples.

    Of 1 (``total_weight``), y and y^2 per DoF (D,); per candidate and DoF (N, K, D)
    of the primitive's mean m = mu_n(t / T_nk) and of its derivative along the
    log duration g = -(t / T_nk) mu_n'(t / T_nk): m, m^2, m y, g, g^2, g m, g y.
    """

    total_weight: float
    y: np.ndarray
    yy: np.ndarray
    m: np.ndarray
    mm: np.ndarray
    my: np.ndarray
    g: np.ndarray
    gg: np.ndarray
    gm: np.ndarray
    gy: np.ndarray
    last_scored: float | None


class BankStep(NamedTuple):
    """A scored sample's new sums, log-posterior and summary, before :meth:`SpeedBank.commit` takes them."""

    sums: _BankSums
    log_posterior: np.ndarray
    summary: tuple


class SpeedBank:
    """The library method's recursive duration estimate (see the module's description).

    Each of the N K candidates ``T_nk`` also keeps the sums of its first-order
    expansion in the log duration, ``mu_n(t / (T_nk e^d)) ~ m + d g``, so that
    its likelihood is evaluated at :data:`SUBSTEPS` offsets d across its cell of
    the grid: the posterior lives on a grid K x SUBSTEPS fine, at the cost of
    the K basis evaluations.

    Parameters
    ----------
    library : ProMPLibrary
    params : mapping
        Validated timing parameters (:func:`validate_timing_parameters`).
    """

    def __init__(self, library: ProMPLibrary, params: Mapping):
        self.library = library
        self.basis = library.basis
        self._scale = library.data_scale()
        self._scaled_means = library.stacked_means() / self._scale[:, None]    # (N, D, M), in each DoF's range
        self._mean_durations = library.durations()[0]                          # D_n
        self.configure(params)
        self.reset()

    def configure(self, params: Mapping) -> None:
        """Take new timing parameters; a change of the candidates starts the estimate over."""
        speeds = speed_candidates(params)
        changed = not hasattr(self, "speeds") or not np.array_equal(speeds, self.speeds)
        self.speeds = speeds
        self.candidate_durations = self._mean_durations[:, None] / speeds[None, :]   # T_nk, (N, K)
        step = math.log(speeds[1] / speeds[0])
        self._offsets = (np.arange(SUBSTEPS) - (SUBSTEPS - 1) / 2) * (step / SUBSTEPS)   # d_j, log duration
        self._spacing = step / SUBSTEPS
        # the fine grid of log speeds, log s_k - d_j, in increasing order along the flattened (k, j)
        self.log_speeds = (np.log(speeds)[:, None] - self._offsets[::-1][None, :]).reshape(-1)
        self._log_prior = log_speed_prior(self.library, self.log_speeds, params["speed_prior_std"])
        self._interval = params["timing_interval"] * self.library.duration
        self._unit = self.library.duration / params["timing_evidence"]         # seconds per unit of evidence
        noise = params["timing_noise"]                                         # in ranges: samples are scaled
        self._noise_floor = NOISE_PRIOR_WEIGHT * noise ** 2                    # nu0 s0^2
        self._scale_penalty = (noise / AFFINE_SCALE_PRIOR_STD) ** 2            # rho_a
        self._shift_penalty = (noise / AFFINE_SHIFT_PRIOR_STD) ** 2            # rho_b
        if changed and hasattr(self, "_sums"):
            self.reset()

    @property
    def n_hypotheses(self) -> int:
        """Durations scored per scored sample, N K SUBSTEPS, whatever the number of samples seen."""
        return self.candidate_durations.size * SUBSTEPS

    def reset(self) -> None:
        """Forget the movement: the estimate is the prior's."""
        n_prims, n_speeds = self.candidate_durations.shape
        n_dofs = self._scaled_means.shape[1]
        per_candidate = {name: np.zeros((n_prims, n_speeds, n_dofs))
                         for name in ("m", "mm", "my", "g", "gg", "gm", "gy")}
        self._sums = _BankSums(total_weight=0.0, y=np.zeros(n_dofs), yy=np.zeros(n_dofs), **per_candidate,
                               last_scored=None)
        self.log_posterior = self._log_prior.copy()
        self._summary = self._summarize(self.log_posterior)

    def _summarize(self, log_posterior):
        return summarize_posterior(log_posterior, self.log_speeds, self._mean_durations, self._spacing)

    def propose(self, t: float, y: np.ndarray) -> BankStep | None:
        """The estimate with the sample ``y`` (D,) at ``t`` s scored, not yet taken (:meth:`commit`).

        None when less than ``timing_interval`` has passed since the last scored sample.
        """
        sums = self._sums
        if sums.last_scored is not None and t - sums.last_scored < self._interval:
            return None
        covered = self._interval if sums.last_scored is None else t - sums.last_scored
        weight = max(covered, 1e-9 * self._unit) / self._unit
        phase = t / self.candidate_durations                                   # (N, K)
        running = phase < 1.0                                                  # after its end a movement rests
        phase = np.minimum(phase, 1.0)
        psi, dpsi = basis_and_slope(self.basis, phase.reshape(-1))
        psi = psi.reshape(*phase.shape, -1)                                    # (N, K, M)
        m = np.einsum("nkm,ndm->nkd", psi, self._scaled_means)                 # mu_n(t / T_nk), in ranges
        slope = np.einsum("nkm,ndm->nkd", dpsi.reshape(psi.shape), self._scaled_means)
        g = -(phase * running)[..., None] * slope                              # d mu_n(t / (T e^d)) / d d
        y = y / self._scale
        wm, wg = weight * m, weight * g
        sums = _BankSums(total_weight=sums.total_weight + weight, y=sums.y + weight * y, yy=sums.yy + weight * y * y,
                         m=sums.m + wm, mm=sums.mm + wm * m, my=sums.my + wm * y,
                         g=sums.g + wg, gg=sums.gg + wg * g, gm=sums.gm + wg * m, gy=sums.gy + wg * y,
                         last_scored=t)
        log_posterior = self._log_prior + self._log_likelihood(sums)
        return BankStep(sums, log_posterior, self._summarize(log_posterior))

    def commit(self, step: BankStep | None) -> None:
        """Take a proposed step (None: nothing to take)."""
        if step is not None:
            self._sums, self.log_posterior, self._summary = step

    def observe(self, t: float, y: np.ndarray) -> bool:
        """Score the sample now if ``timing_interval`` has passed; True if it was scored."""
        step = self.propose(t, y)
        self.commit(step)
        return step is not None

    def _log_likelihood(self, sums: _BankSums) -> np.ndarray:
        """log p(samples | n, s) on the fine grid, up to a constant shared by all, shape (N, K SUBSTEPS)."""
        rho_a, rho_b = self._scale_penalty, self._shift_penalty
        d = self._offsets[None, None, :, None]                                 # (1, 1, J, 1)
        # the regressor r = m + d g at each offset, its sums (N, K, J, D)
        r = sums.m[:, :, None] + d * sums.g[:, :, None]
        rr = sums.mm[:, :, None] + 2 * d * sums.gm[:, :, None] + d * d * sums.gg[:, :, None]
        ry = sums.my[:, :, None] + d * sums.gy[:, :, None]
        # the shift b eliminated: min over b of sum w (y - a r - b)^2 + rho_b b^2 leaves centred sums
        beta = sums.total_weight + rho_b
        cyy = sums.yy - sums.y ** 2 / beta
        cry = ry - r * sums.y / beta
        crr = rr - r * r / beta
        # then min over a of SSE(a) + rho_a (a - 1)^2, per DoF
        residual = np.maximum(cyy + rho_a - (cry + rho_a) ** 2 / (crr + rho_a), 0.0)
        log_likelihood = (-0.5 * (NOISE_PRIOR_WEIGHT + sums.total_weight) * np.log(self._noise_floor + residual)
                          - 0.5 * np.log((crr + rho_a) / rho_a)).sum(axis=3)  # (N, K, J)
        # fine grid in increasing log speed: offset d_j lowers the speed, so j runs backwards
        return log_likelihood[:, :, ::-1].reshape(log_likelihood.shape[0], -1)

    @property
    def state_size(self) -> int:
        """Numbers the estimate keeps for a movement: fixed by N, K and D, whatever the samples seen."""
        return sum(np.size(value) for value in self._sums if value is not None) + self.log_posterior.size

    def estimate(self, step: BankStep | None = None) -> tuple[float, float, float]:
        """(duration, its std, speed relative to the demonstrations) now, or after ``step``."""
        return (self._summary if step is None else step.summary)[:3]

    @property
    def primitive_weights(self) -> np.ndarray:
        """Posterior probability of each primitive, (N,)."""
        return self._summary[3]


def basis_and_slope(basis, phase) -> tuple[np.ndarray, np.ndarray]:
    """The basis Psi(z) and its derivative dPsi/dz at phases (P,), each (P, M).

    For normalized Gaussians psi_m = e_m / sum e: dpsi_m/dz = psi_m (q_m - sum_j psi_j q_j),
    q_m = -(z - c_m) / h.
    """
    psi = basis(phase)
    q = -(np.asarray(phase, dtype=float).reshape(-1, 1) - basis.centers) / basis.variance
    return psi, psi * (q - np.sum(psi * q, axis=1, keepdims=True))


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
        phases = np.linspace(0.0, 1.0, MARGINAL_TABLE_SIZE)
        psi = library.basis(phases)
        means = library.stacked_means()
        blocks = library.stacked_block_covariances()
        self._table_mean = np.einsum("tm,ndm->ntd", psi, means)                            # (N, P, D)
        self._table_variance = (np.einsum("tm,ndml,tl->ntd", psi, blocks, psi)
                                + observation_variance)
        self._mean_durations = library.durations()[0]
        self.configure(params)
        self.reset()

    def configure(self, params: Mapping) -> None:
        self.speeds = speed_candidates(params)
        self.candidate_durations = self._mean_durations[:, None] / self.speeds[None, :]

    @property
    def n_hypotheses(self) -> int:
        return self.candidate_durations.size

    def reset(self) -> None:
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

    def __init__(self, predictor, **timing):
        self.predictor = predictor
        self.timing = validate_timing_parameters(timing)
        library = predictor.library
        if predictor.method == Method.LIBRARY:
            self.estimator = SpeedBank(library, self.timing)
        else:
            observation_variance = (predictor.params["observation_noise"] * library.data_scale()) ** 2
            self.estimator = SpeedGrid(library, self.timing, observation_variance)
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
        self.estimator.configure(merged)

    def reset(self) -> None:
        """Forget the movement so far: the next sample starts a new one."""
        self.predictor.reset()
        self.estimator.reset()
        self.last_time = None
        self._phase = None
        self._fed_duration = None        # the baseline's duration its history was fed with
        self._mode = None

    def update(self, phase, y) -> Prediction:
        """The known-phase mode: feed ``y`` at ``phase`` to the wrapped predictor (its own prediction)."""
        self._enter("update")
        return self.predictor.update(phase, y)

    def _enter(self, mode: str) -> None:
        if self._mode not in (None, mode):
            raise ValueError(f"this movement is fed by {self._mode}(); call reset() before {mode}()")
        self._mode = mode

    def observe(self, t, y) -> TimedPrediction:
        """Feed ``y`` (D,) observed ``t`` s after the movement's first sample; the prediction in time."""
        t = _check_time(t, self.last_time)
        y = np.asarray(y, dtype=float).reshape(-1)
        if y.shape != (self.library.n_dofs,):
            raise ValueError(f"observation has {y.size} values, the library has {self.library.n_dofs} DoFs "
                             f"({', '.join(self.library.dof_names)})")
        self._enter("observe")
        fixed = self.timing["duration"]
        if self.predictor.method == Method.LIBRARY:
            prediction, duration, std, speed = self._observe_library(t, y, fixed)
        else:
            prediction, duration, std, speed = self._observe_baseline(t, y, fixed)
        self.last_time = t
        return self._timed(prediction, t, duration, std, speed)

    def _observe_library(self, t, y, fixed):
        step = None if fixed > 0 else self.estimator.propose(t, y)
        if fixed > 0:
            duration, std, speed = fixed, 0.0, float(self.library.duration / fixed)
        else:
            duration, std, speed = self.estimator.estimate(step)
        phase = t / duration if self._phase is None else max(self._phase, t / duration)
        prediction = self.predictor.update(phase, y)        # a sample it refuses raises here: nothing changed
        self.estimator.commit(step)
        self._phase = phase
        return prediction, duration, std, speed

    def _observe_baseline(self, t, y, fixed):
        step = self.estimator.propose(t, y)
        if fixed > 0:
            duration, std, speed = fixed, 0.0, float(self.library.duration / fixed)
        else:
            duration, std, speed = self.estimator.estimate(step)
        previous = self._fed_duration
        if duration != previous:                            # the history again, at the new phases
            self._feed_history(duration)
        phase = min(t / duration, 1.0)
        try:
            prediction = self.predictor.update(phase, y)
        except Exception:
            if duration != previous:                        # back to the history as it was
                self._feed_history(previous)
            raise
        self.estimator.commit(step)
        self._phase = phase
        return prediction, duration, std, speed

    def _feed_history(self, duration) -> None:
        self.predictor.reset()
        self._fed_duration = duration
        if duration is None:
            return
        times, values = self.estimator.history
        for time, value in zip(times, values):
            self.predictor.update(min(time / duration, 1.0), value)

    def _timed(self, prediction: Prediction, t: float, duration: float, std: float, speed: float) -> TimedPrediction:
        phase = prediction.observed_phase
        rate = 1.0 / duration
        times = _times_of(prediction.phase, t, phase, rate)
        fields = {name: getattr(prediction, name) for name in _PREDICTION_FIELDS}
        total = max(t, t + (1.0 - phase) * duration)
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


def timing_parameter_names(method: str) -> tuple:
    """Every parameter a timed predictor of ``method`` takes: the method's own and the timing ones."""
    return tuple(spec.name for spec in PARAMETERS[method]) + TIMING_NAMES

