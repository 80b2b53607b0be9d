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
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import logsumexp

import promp_predictor_ros.core.speed_bank as bank
from promp_predictor_ros.core.speed_bank import SpeedBank, accumulate, summarize
from promp_predictor_ros.core.timing import TimedPredictor

#: Prior std of the raw-value bank's affine map: pinned.
PINNED_STD = 0.003
#: Random-walk intensity of the filter's phase rate, relative to the rate, per second.
RATE_DRIFT = 0.05
#: ``regressed_remainder``: correlation of the log speed of a movement's remainder with its log speed so far.
REMAINDER_CORRELATION = 0.5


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

    def _timed(self, prediction, t, rate, std, speed):
        duration, phase = self._feed.duration, prediction.observed_phase
        if duration > t and phase < 1.0:
            rate = (1.0 - phase) / (duration - t)
        return super()._timed(prediction, t, rate, std, speed)


class RegressedRemainderPredictor(TimedPredictor):
    """The TimedPredictor whose horizon runs at a speed regressed towards the primitives' mean durations."""

    def _timed(self, prediction, t, rate, std, speed):
        if self.timing["duration"] == 0:
            prior = float(prediction.contributions @ self.library.durations()[0])
            rate *= (self._feed.duration / prior) ** (1.0 - REMAINDER_CORRELATION)
        return super()._timed(prediction, t, rate, std, speed)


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
           "regressed_remainder": (None, RegressedRemainderPredictor)}
