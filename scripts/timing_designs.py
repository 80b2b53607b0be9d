"""The duration estimators compared with the library method's SpeedBank (docs/timing.md).

Used by ``scripts/live_timing_benchmark.py --design``; the kept design lives in
``promp_predictor_ros/core/timing.py``. Each class has the estimator interface
``reset()``, ``propose(t, y) -> step``, ``commit(step)``, ``estimate(step) ->
(duration, std, speed)``.

* ``one_phase``: the SpeedBank, every primitive fed the phase of the estimate's
  mean duration (the layer before the kernel took a phase per primitive).
* ``own_durations``: each primitive fed its own duration estimate T_n, not
  shrunk towards the overall estimate by the primitive's posterior weight.
* ``one_phase_prior``: every primitive fed the overall duration estimate, with
  the time prior in Eq. 10.
* ``no_time_prior``: no log prior of the primitives' time scalings in Eq. 10.
* ``shared_scale``: the SpeedBank with one scale a for all DoFs of a candidate
  (a shift b per DoF), instead of one per DoF.
* ``integrated``: the SpeedBank, but the phase fed to the library method is
  integrated, ``z_k = z_{k-1} + (t_k - t_{k-1}) / T_k``, instead of
  ``max(z_{k-1}, t_k / T_k)``.
* ``raw``: the SpeedBank with its affine map pinned to a = 1, b = 0 (priors of
  std 0.003): the candidates scored on the raw values.
* ``end_at_estimate``: the horizon's time map ends at the estimated duration T:
  phase rate ``(1 - z_k) / (T - t_k)`` ahead of the last observation instead of
  the blend's ``sum_n d_n / T_n``.
* ``regressed_remainder``: the remainder's speed regressed half-way to the
  contributing primitives' mean demonstration duration: the phase rate ahead
  times ``(T / sum_n d_n D_n) ** (1 - REMAINDER_CORRELATION)`` (a person's speed
  in the rest of a movement correlated by 0.5 with the speed so far).
* ``filter``: a phase filter. Per primitive an extended Kalman filter whose
  state is the phase z, the phase rate r (1/s) and the affine map a_d, b_d of
  every DoF (2 + 2D states), observing y = a * mu_n(z) + b; the rate drifts as
  a random walk. The primitives are weighed by their filters' innovation
  likelihoods; a primitive's duration is t + (1 - z) / r.
* ``local_rate``: non-uniform time warping. The library method is fed as the
  kept design (each primitive at ``max(z_(k-1), t / T_n)``), but the remainder
  runs from the current phase at each primitive's *local* phase rate: the
  advance of the bank's phase now ``t / T_n`` over the time it took, both summed
  with weights fading as ``exp(-age / (LOCAL_RATE_MEMORY x the library's mean
  duration))`` (from the start, phase 0 at time 0), instead of the uniform
  ``1 / T_n``.
* ``local_rate_prior``: the same, the local rate an exponential average (over
  ``PRIOR_RATE_MEMORY``) of the phase-now increments that starts at the first
  sample's ``1 / T_n`` (the prior's rate), trusted by ``1 - exp(-t / memory)``.
* ``local_slope``: the local rate the slope of a least-squares line through
  the bank's phase now at the scored samples (phase 0 at time 0 among them),
  weights fading over ``LOCAL_RATE_MEMORY``.
* ``phase_rate_filter``: per primitive a Kalman filter on (phase, phase rate)
  that observes the bank's phase now ``t / T_n`` (its std from the bank's
  duration spread), the rate a random walk of ``FILTER_RATE_DRIFT`` relative
  change per square-root second; the library method is fed the filter's phase
  (never going back) and the remainder runs at the filter's rate.
* ``affine_bank``: affine time maps as hypotheses. Each candidate of the bank
  is also scored at changes eps of its phase rate pivoting at the present,
  ``z(t') = t' / T + eps (t' - t) / T`` (``AFFINE_RATE_CHANGES``, prior std
  ``AFFINE_RATE_PRIOR_STD``), by a second first-order direction
  ``mu ~ m + d g - eps (g + t u)``, ``u = mu' / T`` (five more sums per
  candidate and DoF); the remainder runs at ``E[1 + eps | n] ** AFFINE_LOCAL_REMAINDER / T_n``.
  Numpy only.
* ``learned_remainder``: the remainder's time regressed on the speed so far, per primitive, as its demos
  say: leave-one-demo-out, each left-out demo fed through the kept design, at every
  ``REMAINDER_STOPS`` of its time the pair x = log(T / D_n) (the estimate T against its primitive's mean
  duration), y = log((T_true - t) / (T - t)); per primitive y ~ alpha_n + beta_n x by ridge regression
  (``REMAINDER_RIDGE``, each demo weighing 1). Live, the remainder's phase rate is divided by
  exp(sum_n d_n (alpha_n + beta_n x)), x = log(T / sum_n d_n D_n), clipped to [1/2, 2] (beta_n to
  ``REMAINDER_SLOPES``); the feed is the
  kept design's. beta_n = 0: a movement keeps the speed it started with; beta_n = -1: its remainder
  returns to the primitive's mean duration.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.special import logsumexp

import promp_predictor_ros.core.speed_bank as bank
from promp_predictor_ros.core.basis import normalized_gaussians
from promp_predictor_ros.core.speed_bank import BankState, SpeedBank, accumulate, summarize
from promp_predictor_ros.core.timing import TimedPredictor

#: Prior std of the raw-value bank's affine map: pinned.
PINNED_STD = 0.003
#: Random-walk intensity of the filter's phase rate, relative to the rate, per second.
RATE_DRIFT = 0.05
#: ``local_rate``, ``local_slope``: time constant over which the local phase rate forgets, in library mean
#: durations; ``local_rate_prior``: its average's.
LOCAL_RATE_MEMORY = 0.3
PRIOR_RATE_MEMORY = 1.0
#: ``phase_rate_filter``: random-walk intensity of the phase rate, relative change per square-root second.
FILTER_RATE_DRIFT = 0.1
#: ``affine_bank``: the relative changes of the phase rate at the present each candidate is scored at, and
#: their prior's std.
AFFINE_RATE_CHANGES = (-0.3, -0.15, 0.0, 0.15, 0.3)
AFFINE_RATE_PRIOR_STD = 0.15
AFFINE_LOCAL_REMAINDER = 1.0
#: ``regressed_remainder``: correlation of the log speed of a movement's remainder with its log speed so far.
REMAINDER_CORRELATION = 0.5
#: ``learned_remainder``: the fractions of each left-out demo's time at which its pairs are taken, the ridge
#: weights of alpha and beta (each demo's pairs weigh 1 in all), and the bound of its factor.
REMAINDER_STOPS = np.arange(0.1, 0.91, 0.05)
REMAINDER_RIDGE = (0.1, 0.01)
REMAINDER_FACTOR_BOUND = 2.0
#: ``learned_remainder``: the range of beta, from returning to the primitive's mean duration to keeping the speed.
REMAINDER_SLOPES = (-1.0, 0.0)


class RawValueBank(SpeedBank):
    """The SpeedBank scoring raw values: the affine map's priors pinned to a = 1, b = 0."""

    def configure(self, params):
        super().configure(params)
        noise = self.model.noise_floor / self.model.prior_weight
        self.model = self.model._replace(scale_penalty=noise / PINNED_STD ** 2, shift_penalty=noise / PINNED_STD ** 2)


def shared_scale_step(model, state, next_state, t, y, weight, log_posterior, summary):
    """:func:`bank_step` with one scale a per candidate for all DoFs (samples in each DoF's range)."""
    accumulate(model, state, next_state, t, y, weight)
    total = next_state.total[0]
    sy, syy = next_state.y_sums
    sm, smm, smy, sg, sgg, sgm, sgy = next_state.candidate_sums[:, :, :, None]
    d = model.offsets[::-1][None, None, :, None]
    r, rr, ry = sm + d * sg, smm + 2 * d * sgm + d * d * sgg, smy + d * sgy
    rho_a, beta = model.scale_penalty, total + model.shift_penalty
    cyy = (syy - sy * sy / beta).sum() + rho_a
    cry = (ry - r * sy / beta).sum(axis=3) + rho_a
    crr = (rr - r * r / beta).sum(axis=3) + rho_a
    residual = np.maximum(cyy - cry * cry / crr, 0.0)
    count = total * len(sy)
    log_likelihood = (-0.5 * (model.prior_weight + count) * np.log(model.noise_floor + residual)
                      - 0.5 * np.log(crr / rho_a))
    log_posterior[:] = model.log_prior + log_likelihood.reshape(log_posterior.shape)
    summarize(model, log_posterior, summary)


class SharedScaleBank(SpeedBank):
    """The SpeedBank with one scale a per candidate for all DoFs."""

    def __init__(self, library, params):
        super().__init__(library, params, kernel="numpy")
        self._step = shared_scale_step


class IntegratedPhasePredictor(TimedPredictor):
    """The TimedPredictor feeding the library method an integrated phase z_k = z_(k-1) + dt / T_k."""

    def _observe_library(self, t, y, fixed):
        step = None if fixed > 0 else self.estimator.propose(t, y)
        duration, std, speed = (fixed, 0.0, 1.0) if fixed > 0 else self.estimator.estimate(step)
        phase = t / duration if self._phase is None else self._phase + (t - self.last_time) / duration
        prediction = self.predictor.update(phase, y)
        self.estimator.commit(step)
        self._phase = phase
        return prediction, duration, std, speed, 1.0 / duration


class OnePhasePredictor(TimedPredictor):
    """The TimedPredictor feeding every primitive the phase of the estimate's mean duration."""

    per_primitive = False


class OwnDurationPredictor(TimedPredictor):
    """The TimedPredictor feeding each primitive its own duration estimate T_n, however unlikely the primitive."""

    def _primitive_durations(self, step, duration):
        return self.estimator.primitive_durations(step)


class OnePhasePriorPredictor(TimedPredictor):
    """The TimedPredictor feeding every primitive the overall duration, with the time prior of Eq. 10."""

    def _primitive_durations(self, step, duration):
        return np.full(len(self.library), duration)


class NoTimePriorPredictor(TimedPredictor):
    """The TimedPredictor without the time scaling's prior in Eq. 10 (0 for every primitive)."""

    def _time_prior(self, step):
        return None


class EndAtEstimatePredictor(TimedPredictor):
    """The TimedPredictor whose horizon reaches phase 1 at the estimated duration T."""

    def _timed(self, prediction, t, rate, std, speed, error=0.0):
        duration, phase = self._feed.duration, prediction.observed_phase
        if duration > t and phase < 1.0:
            rate = (1.0 - phase) / (duration - t)
        return super()._timed(prediction, t, rate, std, speed, error)


class RegressedRemainderPredictor(TimedPredictor):
    """The TimedPredictor whose horizon runs at a speed regressed towards the primitives' mean durations."""

    def _timed(self, prediction, t, rate, std, speed, error=0.0):
        if self.timing["duration"] == 0:
            prior = float(prediction.contributions @ self.library.durations()[0])
            rate *= (self._feed.duration / prior) ** (1.0 - REMAINDER_CORRELATION)
        return super()._timed(prediction, t, rate, std, speed, error)


class LearnedRemainderPredictor(TimedPredictor):
    """The TimedPredictor whose remainder runs at the speed each primitive's demos predict from the speed so far
    (``learned_remainder``; :meth:`learn` first, else the kept design's)."""

    coefficients = None                     # (alpha (N,), beta (N,)) in the library's order

    def learn(self, library, demos, stamps):
        self.coefficients = learn_remainder(library, demos, stamps, self.predictor.params, self.timing)

    def _timed(self, prediction, t, rate, std, speed, error=0.0):
        if self.timing["duration"] == 0 and self.coefficients is not None:
            alpha, beta = self.coefficients
            d = prediction.contributions
            x = math.log(self._feed.duration / float(d @ self.library.durations()[0]))
            factor = math.exp(float(d @ (alpha + beta * x)))
            rate /= min(max(factor, 1.0 / REMAINDER_FACTOR_BOUND), REMAINDER_FACTOR_BOUND)
        return super()._timed(prediction, t, rate, std, speed, error)


def learn_remainder(library, demos, stamps, params, timing):
    """Per primitive of ``library`` (alpha (N,), beta (N,)) of ``learned_remainder`` from its training demos;
    0 for a primitive with fewer than 3 timed demos."""
    from promp_predictor_ros.core.evaluation import observed_index
    from promp_predictor_ros.core.library import ProMPLibrary
    from promp_predictor_ros.core.predictors import make_predictor

    alpha, beta = np.zeros(len(library)), np.zeros(len(library))
    for n, name in enumerate(library.names):
        group = demos.get(name, [])
        if len(group) < 3:
            continue
        xs, ys = [], []
        for i in range(len(group)):
            kept = {**demos, name: [d for j, d in enumerate(group) if j != i]}
            kept_stamps = {**stamps, name: [s for j, s in enumerate(stamps[name]) if j != i]}
            loo = ProMPLibrary.train(kept, n_basis=library.basis.n_basis, timestamps=kept_stamps,
                                     dof_names=library.dof_names)
            predictor = TimedPredictor(make_predictor("library", loo, **params), **{**timing, "duration": 0.0})
            times = np.asarray(stamps[name][i], dtype=float)
            times = times - times[0]
            values = np.asarray(group[i], dtype=float).reshape(len(times), -1)
            stops = {observed_index(len(times), f) for f in REMAINDER_STOPS}
            mean_duration = loo[name].duration
            for k in range(max(stops) + 1):
                prediction = predictor.observe(times[k], values[k])
                if k in stops and prediction.duration > times[k]:
                    xs.append(math.log(predictor._feed.duration / mean_duration))
                    ys.append(math.log((times[-1] - times[k]) / (prediction.duration - times[k])))
        x, y, w = np.array(xs), np.array(ys), 1.0 / len(stops)
        gram = w * np.array([[len(x), x.sum()], [x.sum(), x @ x]]) + np.diag(REMAINDER_RIDGE)
        alpha[n], beta[n] = np.linalg.solve(gram, w * np.array([y.sum(), x @ y]))
    beta = np.clip(beta, *REMAINDER_SLOPES)
    return alpha, beta


class LocalRatePredictor(TimedPredictor):
    """The TimedPredictor whose remainder runs at each primitive's local phase rate (see the module's description):
    the bank's phase now t / T_n, its advance over the time since the start, both fading with
    exp(-age / (LOCAL_RATE_MEMORY x the library's mean duration))."""

    def reset(self):
        super().reset()
        self._local = None                 # (time, the bank's phase now (N,), faded advance (N,), faded time)

    def _new_feed(self, step, fixed):
        feed = super()._new_feed(step, fixed)
        if fixed > 0 or not feed.own:
            return feed
        if step is None:
            return feed if self._local is None else feed._replace(inverse_durations=self._local_rate)
        t = step.last_scored
        phase_now = t / feed.durations
        last_time, last_phase, advance, elapsed = (0.0, 0.0, 0.0, 0.0) if self._local is None else self._local
        fade = math.exp(-(t - last_time) / (LOCAL_RATE_MEMORY * self.library.duration))
        advance = advance * fade + (phase_now - last_phase)
        elapsed = elapsed * fade + (t - last_time)
        self._local = (t, phase_now, advance, elapsed)
        rate = advance / elapsed if elapsed > 0 else 1.0 / feed.durations
        self._local_rate = np.clip(rate, self._rate_bounds[0], self._rate_bounds[1])
        return feed._replace(inverse_durations=self._local_rate)

    @property
    def _rate_bounds(self):
        durations = self.library.durations()[0]
        return self.timing["speed_min"] / durations, self.timing["speed_max"] / durations


class PriorRatePredictor(LocalRatePredictor):
    """``local_rate_prior``: the local rate an exponential average of the bank's phase-now increments started at the
    prior's rate 1 / T_n of the first sample, trusted by 1 - exp(-t / PRIOR_RATE_MEMORY)."""

    def _new_feed(self, step, fixed):
        feed = TimedPredictor._new_feed(self, step, fixed)
        if fixed > 0 or not feed.own:
            return feed
        if step is None:
            return feed if self._local is None else feed._replace(inverse_durations=self._local_rate)
        t = step.last_scored
        memory = PRIOR_RATE_MEMORY * self.library.duration
        phase_now = t / feed.durations
        if self._local is None:
            rate = 1.0 / feed.durations
        else:
            last_time, last_phase, rate = self._local
            measured = (phase_now - last_phase) / (t - last_time)
            rate = rate + (1.0 - math.exp(-(t - last_time) / memory)) * (measured - rate)
        rate = np.clip(rate, self._rate_bounds[0], self._rate_bounds[1])
        self._local = (t, phase_now, rate)
        weight = 1.0 - math.exp(-t / memory)
        self._local_rate = np.exp(weight * np.log(rate) + (1.0 - weight) * np.log(1.0 / feed.durations))
        return feed._replace(inverse_durations=self._local_rate)


class LocalSlopePredictor(LocalRatePredictor):
    """The remainder at each primitive's local phase rate: the slope of a weighted least-squares line through the
    bank's phase now at the scored samples (the start, phase 0 at time 0, among them), weights fading with
    ``exp(-age / (LOCAL_RATE_MEMORY x the library's mean duration))``."""

    def reset(self):
        super().reset()
        self._sums = None                  # per primitive: weighted sums of 1, t, z, t^2, t z (5, N)
        self._slope_time = 0.0

    def _new_feed(self, step, fixed):
        feed = TimedPredictor._new_feed(self, step, fixed)
        if fixed > 0 or not feed.own or step is None:
            return feed if self._sums is None else feed._replace(inverse_durations=self._slope_rate)
        t = step.last_scored
        phase_now = t / feed.durations
        interval = self.timing["timing_interval"] * self.library.duration
        if self._sums is None:                                   # the start: phase 0 at time 0
            self._sums = np.zeros((5, len(phase_now)))
            self._sums[0] = interval
        covered = max(t - self._slope_time, interval)
        self._sums *= math.exp(-covered / (LOCAL_RATE_MEMORY * self.library.duration))
        self._sums += covered * np.stack([np.ones_like(phase_now), np.full_like(phase_now, t), phase_now,
                                          np.full_like(phase_now, t * t), t * phase_now])
        self._slope_time = t
        w, st, sz, stt, stz = self._sums
        spread = stt * w - st * st
        rate = np.where(spread > 0, (stz * w - st * sz) / np.maximum(spread, 1e-300), 1.0 / feed.durations)
        self._slope_rate = np.clip(rate, self._rate_bounds[0], self._rate_bounds[1])
        return feed._replace(inverse_durations=self._slope_rate)


class PhaseRateFilterPredictor(TimedPredictor):
    """The TimedPredictor with a (phase, phase rate) Kalman filter per primitive on the bank's phase now."""

    def reset(self):
        super().reset()
        self._filter = None                # (time, state (N, 2), covariance (N, 2, 2))

    def _new_feed(self, step, fixed):
        feed = super()._new_feed(step, fixed)
        if fixed > 0 or not feed.own:
            return feed
        t = step.last_scored if step is not None else (0.0 if self._filter is None else self._filter[0])
        measured = t / feed.durations                                       # the bank's phase now
        relative = max(feed.std / feed.duration, 1e-3)
        noise = (np.maximum(measured, 1e-3) * relative) ** 2
        if self._filter is None:
            state = np.stack([measured, 1.0 / feed.durations], axis=1)
            covariance = np.zeros((len(measured), 2, 2))
            covariance[:, 0, 0] = noise
            covariance[:, 1, 1] = (relative / feed.durations) ** 2
        else:
            last, state, covariance = self._filter
            dt = t - last
            state = state.copy()
            state[:, 0] += dt * state[:, 1]
            drift = (FILTER_RATE_DRIFT * state[:, 1]) ** 2
            covariance = covariance.copy()
            c00, c01, c11 = covariance[:, 0, 0], covariance[:, 0, 1], covariance[:, 1, 1]
            covariance[:, 0, 0] = c00 + 2 * dt * c01 + dt * dt * c11 + drift * dt ** 3 / 3
            covariance[:, 0, 1] = covariance[:, 1, 0] = c01 + dt * c11 + drift * dt ** 2 / 2
            covariance[:, 1, 1] = c11 + drift * dt
            innovation = measured - state[:, 0]
            total = covariance[:, 0, 0] + noise
            gain = covariance[:, :, 0] / total[:, None]                      # (N, 2)
            state += gain * innovation[:, None]
            covariance = covariance - gain[:, :, None] * covariance[:, None, 0, :]
        low, high = self.timing["speed_min"] / self.library.durations()[0], \
            self.timing["speed_max"] / self.library.durations()[0]
        state[:, 1] = np.clip(state[:, 1], low, high)
        self._filter = (t, state, covariance)
        return feed._replace(inverse_durations=state[:, 1].copy())

    def _observe_library(self, t, y, fixed):
        if fixed > 0:
            return super()._observe_library(t, y, fixed)
        step = self.estimator.propose(t, y)
        feed = self._feed if step is None and self._feed is not None else self._new_feed(step, fixed)
        last, state, _ = self._filter
        target = state[:, 0] + (t - last) * state[:, 1]
        phases = target if self._phase is None else np.maximum(self._phase, target)
        prediction = self.predictor.update_phases(phases, y, feed.time_prior)
        self.estimator.commit(step)
        self._phase = phases
        self._feed = feed
        rate = float(prediction.contributions @ feed.inverse_durations)
        return prediction, feed.duration, feed.std, feed.speed, rate


class AffineStep(NamedTuple):
    state: BankState
    last_scored: float
    log_posterior: np.ndarray
    summary: np.ndarray
    rate_factors: np.ndarray          # E[1 + eps | n] (N,): the phase rate now relative to the candidate's


def affine_step(model, state, t, y, weight, changes, change_log_prior):
    """The SpeedBank's step with a second first-order direction per candidate: a change eps of the phase rate
    pivoting at the present t, z(t') = t' / T + eps (t' - t) / T, mu ~ m + d g - eps e, e = g + t u."""
    y = y * model.inverse_scale
    phase = t / model.candidate_durations
    running = phase < 1.0
    phase = np.minimum(phase, 1.0)
    psi = normalized_gaussians(phase.reshape(-1), model.centers, model.basis_variance).reshape(
        phase.shape + model.centers.shape)
    q = (model.centers - phase[..., None]) / model.basis_variance
    dpsi = psi * (q - np.sum(psi * q, axis=2, keepdims=True))
    m = psi @ model.means_by_basis
    slope = (running / model.candidate_durations)[..., None] * (dpsi @ model.means_by_basis)   # u = mu' / T
    g = -t * slope
    wm, wg, wu = weight * m, weight * g, weight * slope
    total = state.total[0] + weight
    y_sums = state.y_sums + weight * np.stack([y, y * y])
    sums = state.candidate_sums + np.stack([wm, wm * m, wm * y, wg, wg * g, wg * m, wg * y,
                                            wu, wu * slope, wu * m, wu * y, wu * g])
    next_state = BankState(np.array([total]), y_sums, sums)
    sm, smm, smy, sg, sgg, sgm, sgy, su, suu, sum_, suy, sug = sums[:, :, :, None, None]     # (N, K, 1, 1, D)
    d = model.offsets[::-1][None, None, :, None, None]
    rho = -np.asarray(changes)[None, None, None, :, None]                                   # mu ~ m + a g + b t u
    a, b = d + rho, rho * t
    r = sm + a * sg + b * su
    rr = smm + 2 * a * sgm + 2 * b * sum_ + a * a * sgg + 2 * a * b * sug + b * b * suu
    ry = smy + a * sgy + b * suy
    sy, syy = y_sums
    rho_a, beta = model.scale_penalty, total + model.shift_penalty
    cyy = syy - sy * sy / beta + rho_a
    cry = ry - r * sy / beta + rho_a
    crr = rr - r * r / beta + rho_a
    residual = np.maximum(cyy - cry * cry / crr, 0.0)
    log_likelihood = (-0.5 * (model.prior_weight + total) * np.log(model.noise_floor + residual)
                      - 0.5 * np.log(np.maximum(crr, 1e-300) / rho_a)).sum(axis=4)         # (N, K, J, I)
    n, k, j, i = log_likelihood.shape
    full = model.log_prior.reshape(n, k, j)[..., None] + change_log_prior[None, None, None, :] + log_likelihood
    full = full.reshape(n, k * j, i)
    top = np.max(full, axis=2, keepdims=True)
    top = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):                  # the sub-offsets outside the speed range: log 0
        log_posterior = np.log(np.exp(full - top).sum(axis=2)) + top[..., 0]
    summary = np.empty(3 + 3 * n)
    summarize(model, log_posterior, summary)
    flat = full.reshape(n, -1)
    flat_top = flat.max(axis=1, keepdims=True)
    within = np.exp(flat - flat_top).reshape(n, k * j, i)
    within /= within.sum(axis=(1, 2), keepdims=True)
    rate_factors = 1.0 + within.sum(axis=1) @ np.asarray(changes)
    return next_state, log_posterior, summary, rate_factors


class AffineTimeBank(SpeedBank):
    """``affine_bank``: the SpeedBank whose candidates are also scored at changes of the phase rate at the
    present (affine time maps), numpy only."""

    def __init__(self, library, params):
        super().__init__(library, params, kernel="numpy")

    def reset(self):
        super().reset()
        n, k = self.model.candidate_durations.shape
        self._state = BankState(np.zeros(1), np.zeros((2, self.model.inverse_scale.shape[0])),
                                np.zeros((12, n, k, self.model.inverse_scale.shape[0])))
        self.rate_factors = np.ones(n)
        changes = np.asarray(AFFINE_RATE_CHANGES)
        log_prior = -0.5 * (changes / AFFINE_RATE_PRIOR_STD) ** 2
        self._change_log_prior = log_prior - logsumexp(log_prior)

    def propose(self, t, y):
        if self._last_scored is not None and t - self._last_scored < self._interval:
            return None
        covered = self._interval if self._last_scored is None else t - self._last_scored
        weight = max(covered, 1e-9 * self._unit) / self._unit
        state = self._state
        if self._memory > 0:
            state = BankState(*(array * math.exp(-covered / self._memory) for array in state))
        next_state, log_posterior, summary, factors = affine_step(
            self.model, state, float(t), np.asarray(y, dtype=float), weight, AFFINE_RATE_CHANGES,
            self._change_log_prior)
        return AffineStep(next_state, float(t), log_posterior, summary, factors)

    def commit(self, step):
        if step is not None:
            self._state, self._last_scored, self.log_posterior, self._summary, self.rate_factors = step


class AffineRatePredictor(TimedPredictor):
    """``affine_bank``'s layer: the remainder at each primitive's rate now, E[1 + eps | n] / T_n."""

    def _new_feed(self, step, fixed):
        feed = super()._new_feed(step, fixed)
        if fixed > 0 or not feed.own:
            return feed
        factors = self.estimator.rate_factors if step is None else step.rate_factors
        factors = factors ** AFFINE_LOCAL_REMAINDER
        return feed._replace(inverse_durations=factors / feed.durations)


class PhaseFilter:
    """Per primitive an EKF on (phase, phase rate, a_d, b_d); see the module's description."""

    def __init__(self, library, params):
        self.library = library
        self.basis = library.basis
        self._scale = library.data_scale()
        self._means = library.stacked_means() / self._scale[:, None]          # in ranges
        step = 1e-4
        self._durations, stds = library.durations()
        self._log_spread = np.sqrt((stds / self._durations) ** 2 + params["speed_prior_std"] ** 2)
        self._noise = params["timing_noise"] ** 2                             # in ranges^2
        self._interval = params["timing_interval"] * library.duration
        self._unit = library.duration / params["timing_evidence"]
        self._step = step
        self.reset()

    def reset(self):
        n, d = len(self.library), self.library.n_dofs
        size = 2 + 2 * d
        self._x = np.zeros((n, size))
        self._x[:, 1] = 1.0 / self._durations
        self._x[:, 2:2 + d] = 1.0
        self._P = np.zeros((n, size, size))
        self._P[:, 0, 0] = 1e-6
        self._P[:, 1, 1] = (self._x[:, 1] * self._log_spread) ** 2
        self._P[:, 2:2 + d, 2:2 + d] = np.eye(d) * bank.AFFINE_SCALE_PRIOR_STD ** 2
        self._P[:, 2 + d:, 2 + d:] = np.eye(d) * bank.AFFINE_SHIFT_PRIOR_STD ** 2
        self._log_weight = np.full(n, -math.log(n))
        self._time = 0.0
        self._last_scored = None
        self._summary = self._summarize(self._x, self._P, self._log_weight, 0.0)

    def propose(self, t, y):
        if self._last_scored is not None and t - self._last_scored < self._interval:
            return None
        covered = self._interval if self._last_scored is None else t - self._last_scored
        weight = max(covered, 1e-9) / self._unit
        dt = t - self._time
        n, d = len(self.library), self.library.n_dofs
        x, P = self._x.copy(), self._P.copy()
        x[:, 0] += x[:, 1] * dt                                               # predict
        F = np.eye(2 + 2 * d)
        F[0, 1] = dt
        P = F @ P @ F.T
        q = (RATE_DRIFT * x[:, 1]) ** 2
        P[:, 0, 0] += q * dt ** 3 / 3
        P[:, 0, 1] += q * dt ** 2 / 2
        P[:, 1, 0] += q * dt ** 2 / 2
        P[:, 1, 1] += q * dt
        z = np.clip(x[:, 0], 0.0, 1.0)
        psi = self.basis(z)                                                   # (N, M)
        slope = (self.basis(np.minimum(z + self._step, 1.0)) - self.basis(np.maximum(z - self._step, 0.0)))
        slope /= (np.minimum(z + self._step, 1.0) - np.maximum(z - self._step, 0.0))[:, None]
        mean = np.einsum("nm,ndm->nd", psi, self._means)                     # (N, D)
        derivative = np.einsum("nm,ndm->nd", slope, self._means)
        a, b = x[:, 2:2 + d], x[:, 2 + d:]
        innovation = y / self._scale - (a * mean + b)                          # (N, D)
        H = np.zeros((n, d, 2 + 2 * d))
        H[:, :, 0] = a * derivative
        H[:, np.arange(d), 2 + np.arange(d)] = mean
        H[:, np.arange(d), 2 + d + np.arange(d)] = 1.0
        S = H @ P @ H.transpose(0, 2, 1) + np.eye(d) * self._noise / weight
        gain = P @ H.transpose(0, 2, 1) @ np.linalg.inv(S)
        x = x + np.einsum("nsd,nd->ns", gain, innovation)
        P = P - gain @ H @ P
        P = 0.5 * (P + P.transpose(0, 2, 1))
        x[:, 1] = np.maximum(x[:, 1], 1e-3 / self._durations)
        sign, logdet = np.linalg.slogdet(S)
        quadratic = np.einsum("nd,nd->n", innovation, np.linalg.solve(S, innovation[..., None])[..., 0])
        log_weight = self._log_weight - 0.5 * (logdet + quadratic)
        log_weight -= logsumexp(log_weight)
        return (x, P, log_weight, t, self._summarize(x, P, log_weight, t))

    def _summarize(self, x, P, log_weight, t):
        weights = np.exp(log_weight)
        rate = x[:, 1]
        durations = np.clip(t + (1.0 - np.minimum(x[:, 0], 1.0)) / rate, self._durations / 2, self._durations * 2)
        variance = (np.sqrt(np.maximum(P[:, 1, 1], 0)) / rate * (durations - t)) ** 2
        duration = float(weights @ durations)
        std = math.sqrt(float(weights @ (variance + (durations - duration) ** 2)))
        speed = float(weights @ (rate * self._durations))
        return duration, std, speed

    def commit(self, step):
        if step is not None:
            self._x, self._P, self._log_weight, self._time, self._summary = step
            self._last_scored = self._time

    def estimate(self, step=None):
        return self._summary if step is None else step[4]

    def configure(self, params):
        pass


#: design name: (estimator class or None for the kept SpeedBank, predictor class or None for TimedPredictor)
DESIGNS = {"bank": (None, None), "one_phase": (None, OnePhasePredictor), "own_durations": (None, OwnDurationPredictor),
           "no_time_prior": (None, NoTimePriorPredictor), "one_phase_prior": (None, OnePhasePriorPredictor),
           "shared_scale": (SharedScaleBank, OnePhasePredictor), "integrated": (None, IntegratedPhasePredictor),
           "raw": (RawValueBank, OnePhasePredictor), "filter": (PhaseFilter, OnePhasePredictor),
           "end_at_estimate": (None, EndAtEstimatePredictor),
           "regressed_remainder": (None, RegressedRemainderPredictor),
           "learned_remainder": (None, LearnedRemainderPredictor),
           "local_rate": (None, LocalRatePredictor), "local_rate_prior": (None, PriorRatePredictor),
           "local_slope": (None, LocalSlopePredictor), "phase_rate_filter": (None, PhaseRateFilterPredictor),
           "affine_bank": (AffineTimeBank, AffineRatePredictor)}
