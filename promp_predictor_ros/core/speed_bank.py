"""The library method's recursive estimate of a movement's duration: a bank of candidate speeds per primitive.

Per primitive n, K candidate durations ``T_nk = D_n / s_k`` (the speeds s_k
log-spaced over ``[speed_min, speed_max]`` around the primitive's mean
demonstration duration D_n). A candidate is scored by how well the primitive's
mean, replayed at that duration, fits the samples seen so far **after its best
affine map per DoF**, ``y_d ~ a_d mu_nd(t / T_nk) + b_d`` (a and b with weak
Gaussian priors around 1 and 0), so that a scaled or shifted movement is scored
on its shape. Each candidate also carries the first-order expansion of its
primitive in the log duration, ``mu_n(t / (T_nk e^d)) ~ m + d g``, so that its
likelihood is evaluated at :data:`SUBSTEPS` offsets d across its cell of the
grid: the posterior lives on a grid of K x SUBSTEPS log speeds per primitive,
at the cost of K basis evaluations.

Everything a candidate needs is a handful of weighted sums over the scored
samples (of m, m^2, m y, g, g^2, g m, g y per DoF, and of 1, y, y^2 shared by
all): a sample costs the same however many came before it, and no sample is
ever fed again. Samples are scored at most every ``timing_interval`` of the
library's mean duration, each weighted by the time it covers in units of
``duration / timing_evidence``, so that the cost and the evidence per second do
not depend on the sample rate. Old samples fade: before a scored sample every
sum is multiplied by ``exp(-dt / memory)`` (``timing_memory`` times the
library's mean duration; 0 keeps every sample), so that the estimate follows
the movement's current speed (a movement that slows down at its end).

The evidence of a candidate is, per DoF, the Student-t marginal likelihood of
its affine fit with unknown noise, ``-(nu0 + W)/2 log(nu0 s0^2 + SSE) - 1/2
log((c_rr + rho_a) / rho_a)`` (W the total weight, s0 = ``timing_noise`` of
the DoF's range, nu0 = :data:`NOISE_PRIOR_WEIGHT` pseudo-samples; the second
term is the Occam factor of a). The prior is Gaussian in the log speed, with
the primitive's relative duration spread in the library and
``speed_prior_std`` in quadrature; primitives are a priori equally likely. The
estimate: primitive n's duration ``D_n exp(-E[log s | n])``, their mean over the
primitives' posterior weights, with the spread of both as its std. Each
primitive's own duration (:meth:`SpeedBank.primitive_durations`) and log
posterior (:meth:`SpeedBank.time_prior`) feed the library method a phase per
primitive and the prior of its time scaling (:mod:`.timing`).

:func:`bank_step` is the numpy code of one scored sample and
:func:`bank_step_compiled` its numba twin (same signature; :data:`BANK_STEPS`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from .basis import normalized_gaussians
from .library import ProMPLibrary
from .library_method import Kernel, resolve_kernel
from .library_method.basis_row import normalized_row
from .library_method.twins import NUMBA_IMPORT_ERROR, compiled_twin

#: Pseudo-samples of the noise prior of the shape likelihood (nu0): how much ``timing_noise``
#: counts against the residuals of the observed samples.
NOISE_PRIOR_WEIGHT = 4.0
#: Prior standard deviation of the affine map: the scale a around 1, and the shift b around 0 as a
#: fraction of each DoF's range.
AFFINE_SCALE_PRIOR_STD = 0.2
AFFINE_SHIFT_PRIOR_STD = 1.0
#: Offsets at which each candidate duration's likelihood is evaluated across its cell of the grid.
SUBSTEPS = 5
#: The sums kept per candidate and DoF, in the order of ``candidate_sums``.
CANDIDATE_SUMS = ("m", "mm", "my", "g", "gg", "gm", "gy")


def speed_candidates(params: Mapping) -> np.ndarray:
    """The K candidate speeds s_k, log-spaced over [speed_min, speed_max]."""
    return np.geomspace(params["speed_min"], params["speed_max"], params["speed_candidates"])


def logsumexp(values: np.ndarray, axis: int) -> np.ndarray:
    """log(sum(exp(values))) along ``axis``, shifted by the maximum."""
    top = np.max(values, axis=axis, keepdims=True)
    return np.squeeze(np.log(np.sum(np.exp(values - top), axis=axis, keepdims=True)) + top, axis=axis)


def speed_spread(library: ProMPLibrary, prior_std: float) -> np.ndarray:
    """The prior's std of each primitive's log speed (N,): its relative duration spread and ``prior_std`` in
    quadrature."""
    durations, stds = library.durations()
    return np.sqrt((stds / durations) ** 2 + prior_std ** 2)


def log_speed_prior(library: ProMPLibrary, log_speeds: np.ndarray, prior_std: float) -> np.ndarray:
    """log p(n, s) on a grid of log speeds (L,): primitives equally likely, log s ~ N(0, spread_n^2), (N, L).

    ``spread_n^2 = (std_n / D_n)^2 + prior_std^2``: the primitive's relative duration spread in the
    library and ``speed_prior_std`` in quadrature.
    """
    spread = speed_spread(library, prior_std)[:, None]
    log_prior = -0.5 * (log_speeds[None, :] / spread) ** 2
    log_prior -= logsumexp(log_prior, axis=1)[:, None]
    return log_prior - math.log(len(library))


class BankModel(NamedTuple):
    """What a bank step needs of the library and the parameters, made once."""

    candidate_durations: np.ndarray  # T_nk, (N, K)
    means_by_basis: np.ndarray       # mu_n in each DoF's range, (N, M, D)
    centers: np.ndarray              # c_m, (M,)
    basis_variance: float            # h
    inverse_scale: np.ndarray        # 1 / each DoF's range, (D,)
    offsets: np.ndarray              # d_j in the log duration, increasing, (J,)
    log_prior: np.ndarray            # (N, K J), columns increasing in log speed; -inf outside the speed range
    log_speeds: np.ndarray           # (K J,)
    mean_durations: np.ndarray       # D_n, (N,)
    spacing: float                   # of the fine grid of log speeds
    scale_penalty: float             # rho_a
    shift_penalty: float             # rho_b
    noise_floor: float               # nu0 s0^2
    prior_weight: float              # nu0


class BankState(NamedTuple):
    """A movement's sums: ``total`` (1,) = [W], ``y_sums`` (2, D) = [y, y^2], ``candidate_sums`` (7, N, K, D)."""

    total: np.ndarray
    y_sums: np.ndarray
    candidate_sums: np.ndarray


def new_state(model: BankModel) -> BankState:
    n_prims, n_speeds = model.candidate_durations.shape
    n_dofs = model.inverse_scale.shape[0]
    return BankState(np.zeros(1), np.zeros((2, n_dofs)), np.zeros((len(CANDIDATE_SUMS), n_prims, n_speeds, n_dofs)))


# ------------------------------------------------------------------ one step, numpy
def bank_step(model, state, next_state, t, y, weight, log_posterior, summary):
    """Score the sample ``y`` (D,) at ``t`` with ``weight``: ``state``'s sums plus this sample into ``next_state``.

    Writes the log-posterior (N, K J) and ``summary`` (3 + 2 N,): duration, its std, the speed relative
    to the demonstrations, each primitive's posterior weight, each primitive's duration.
    """
    accumulate(model, state, next_state, t, y, weight)
    log_posterior[:] = model.log_prior + shape_log_likelihood(model, next_state)
    summarize(model, log_posterior, summary)


def accumulate(model, state, next_state, t, y, weight) -> None:
    """``state``'s sums plus the sample ``y`` at ``t`` with ``weight``, into ``next_state``."""
    y = y * model.inverse_scale
    phase = t / model.candidate_durations                                  # (N, K)
    running = phase < 1.0                                                  # after its end a movement rests
    phase = np.minimum(phase, 1.0)
    psi = normalized_gaussians(phase.reshape(-1), model.centers, model.basis_variance).reshape(
        phase.shape + model.centers.shape)                                 # (N, K, M)
    q = (model.centers - phase[..., None]) / model.basis_variance          # d exponent / d z
    dpsi = psi * (q - np.sum(psi * q, axis=2, keepdims=True))
    m = psi @ model.means_by_basis                                         # mu_n(t / T_nk), (N, K, D)
    g = -(phase * running)[..., None] * (dpsi @ model.means_by_basis)      # d mu_n(t / (T e^d)) / d d
    wm, wg = weight * m, weight * g
    next_state.total[0] = state.total[0] + weight
    next_state.y_sums[:] = state.y_sums + weight * np.stack([y, y * y])
    next_state.candidate_sums[:] = state.candidate_sums + np.stack([wm, wm * m, wm * y, wg, wg * g, wg * m, wg * y])


def shape_log_likelihood(model, state) -> np.ndarray:
    """log p(samples | n, s) (N, K J), up to a constant shared by all, from the sums of ``state``.

    Per DoF, at each offset d of each candidate the regressor r = m + d g; the shift b and then the
    scale a of ``y ~ a r + b`` eliminated in closed form leave the residual SSE.
    """
    total = state.total[0]
    sy, syy = state.y_sums
    sm, smm, smy, sg, sgg, sgm, sgy = state.candidate_sums[:, :, :, None]   # (N, K, 1, D) each
    d = model.offsets[::-1][None, None, :, None]                           # increasing log speed
    r = sm + d * sg
    rr = smm + 2 * d * sgm + d * d * sgg
    ry = smy + d * sgy
    rho_a, beta = model.scale_penalty, total + model.shift_penalty
    cyy = syy - sy * sy / beta + rho_a                                     # b eliminated,
    cry = ry - r * sy / beta + rho_a
    crr = rr - r * r / beta + rho_a
    residual = np.maximum(cyy - cry * cry / crr, 0.0)                      # then a
    log_likelihood = (-0.5 * (model.prior_weight + total) * np.log(model.noise_floor + residual)
                      - 0.5 * np.log(crr / rho_a)).sum(axis=3)
    return log_likelihood.reshape(log_likelihood.shape[0], -1)


def summarize(model, log_posterior, summary) -> None:
    """Write ``summary`` (3 + 3 N,) of the log-posterior (N, K J): duration, its std, speed, the primitives'
    weights, their durations D_n exp(-E[log s | n]) and their log posteriors log p(n | samples)."""
    top = log_posterior.max(axis=1)
    within = np.exp(log_posterior - top[:, None])
    mass = within.sum(axis=1)
    within /= mass[:, None]                                                # p(s | n)
    primitive_log = np.log(mass) + top
    weights = np.exp(primitive_log - primitive_log.max())
    total = weights.sum()
    weights /= total
    mean_log = within @ model.log_speeds
    var_log = np.maximum(within @ model.log_speeds ** 2 - mean_log ** 2, model.spacing ** 2 / 12.0)
    durations = model.mean_durations * np.exp(-mean_log)
    duration = weights @ durations
    variance = weights @ (durations ** 2 * var_log + (durations - duration) ** 2)
    summary[0] = duration
    summary[1] = math.sqrt(max(variance, 0.0))
    summary[2] = weights @ np.exp(mean_log)
    n_prims = len(weights)
    summary[3:3 + n_prims] = weights
    summary[3 + n_prims:3 + 2 * n_prims] = durations
    # log p(n | samples) = log p_n - log sum_j p_j, finite where the weight underflows
    summary[3 + 2 * n_prims:] = primitive_log - (primitive_log.max() + math.log(total))


# ------------------------------------------------------------------ one step, compiled
@compiled_twin
def bank_step_compiled(model, state, next_state, t, y, weight, log_posterior, summary):
    """:func:`bank_step` in loops."""
    n_prims, n_speeds = model.candidate_durations.shape
    n_basis, n_dofs = model.means_by_basis.shape[1:]
    n_offsets = model.offsets.shape[0]
    h = model.basis_variance
    total = state.total[0] + weight
    next_state.total[0] = total
    ys = np.empty(n_dofs)
    for k in range(n_dofs):
        ys[k] = y[k] * model.inverse_scale[k]
        next_state.y_sums[0, k] = state.y_sums[0, k] + weight * ys[k]
        next_state.y_sums[1, k] = state.y_sums[1, k] + weight * ys[k] * ys[k]
    psi = np.empty(n_basis)
    slope = np.empty(n_basis)
    old, new = state.candidate_sums, next_state.candidate_sums
    for n in range(n_prims):
        for s in range(n_speeds):
            z = t / model.candidate_durations[n, s]
            factor = -z if z < 1.0 else 0.0
            z = min(z, 1.0)
            normalized_row(model.centers, h, z, psi)
            mean_q = 0.0
            for i in range(n_basis):
                mean_q += psi[i] * (model.centers[i] - z) / h
            for i in range(n_basis):
                slope[i] = psi[i] * ((model.centers[i] - z) / h - mean_q)
            for k in range(n_dofs):
                m = 0.0
                g = 0.0
                for i in range(n_basis):
                    m += psi[i] * model.means_by_basis[n, i, k]
                    g += slope[i] * model.means_by_basis[n, i, k]
                g *= factor
                wm, wg = weight * m, weight * g
                new[0, n, s, k] = old[0, n, s, k] + wm
                new[1, n, s, k] = old[1, n, s, k] + wm * m
                new[2, n, s, k] = old[2, n, s, k] + wm * ys[k]
                new[3, n, s, k] = old[3, n, s, k] + wg
                new[4, n, s, k] = old[4, n, s, k] + wg * g
                new[5, n, s, k] = old[5, n, s, k] + wg * m
                new[6, n, s, k] = old[6, n, s, k] + wg * ys[k]

    rho_a = model.scale_penalty
    beta = total + model.shift_penalty
    count = -0.5 * (model.prior_weight + total)
    cyy = np.empty(n_dofs)
    for k in range(n_dofs):
        cyy[k] = next_state.y_sums[1, k] - next_state.y_sums[0, k] ** 2 / beta + rho_a
    for n in range(n_prims):
        for s in range(n_speeds):
            for j in range(n_offsets):
                d = model.offsets[n_offsets - 1 - j]
                # sums of logs as logs of products, taken out whenever a product leaves [1e-100, 1e100]
                fit, fit_log = 1.0, 0.0
                occam, occam_log = 1.0, 0.0
                for k in range(n_dofs):
                    sy = next_state.y_sums[0, k]
                    r = new[0, n, s, k] + d * new[3, n, s, k]
                    rr = new[1, n, s, k] + 2.0 * d * new[5, n, s, k] + d * d * new[4, n, s, k]
                    ry = new[2, n, s, k] + d * new[6, n, s, k]
                    cry = ry - r * sy / beta + rho_a
                    crr = rr - r * r / beta + rho_a
                    fit *= model.noise_floor + max(cyy[k] - cry * cry / crr, 0.0)
                    occam *= crr / rho_a
                    if not 1e-100 < fit < 1e100:
                        fit_log += math.log(fit)
                        fit = 1.0
                    if not 1e-100 < occam < 1e100:
                        occam_log += math.log(occam)
                        occam = 1.0
                column = s * n_offsets + j
                log_posterior[n, column] = (model.log_prior[n, column] + count * (fit_log + math.log(fit))
                                            - 0.5 * (occam_log + math.log(occam)))

    n_columns = log_posterior.shape[1]
    weights = np.empty(n_prims)
    durations = np.empty(n_prims)
    var_logs = np.empty(n_prims)
    speeds = np.empty(n_prims)
    for n in range(n_prims):
        top = -np.inf
        for c in range(n_columns):
            top = max(top, log_posterior[n, c])
        mass = 0.0
        first = 0.0
        second = 0.0
        for c in range(n_columns):
            p = math.exp(log_posterior[n, c] - top)
            mass += p
            first += p * model.log_speeds[c]
            second += p * model.log_speeds[c] ** 2
        mean_log = first / mass
        var_logs[n] = max(second / mass - mean_log * mean_log, model.spacing ** 2 / 12.0)
        durations[n] = model.mean_durations[n] * math.exp(-mean_log)
        speeds[n] = math.exp(mean_log)
        weights[n] = math.log(mass) + top
    top = weights.max()
    norm = 0.0
    for n in range(n_prims):
        summary[3 + 2 * n_prims + n] = weights[n]
        weights[n] = math.exp(weights[n] - top)
        norm += weights[n]
    # log p(n | samples) = log p_n - log sum_j p_j
    log_norm = top + math.log(norm)
    for n in range(n_prims):
        summary[3 + 2 * n_prims + n] -= log_norm
    duration = 0.0
    speed = 0.0
    for n in range(n_prims):
        weights[n] /= norm
        duration += weights[n] * durations[n]
        speed += weights[n] * speeds[n]
    variance = 0.0
    for n in range(n_prims):
        variance += weights[n] * (durations[n] ** 2 * var_logs[n] + (durations[n] - duration) ** 2)
    summary[0] = duration
    summary[1] = math.sqrt(max(variance, 0.0))
    summary[2] = speed
    summary[3:3 + n_prims] = weights
    summary[3 + n_prims:3 + 2 * n_prims] = durations


#: One scored sample per kernel of the library method.
BANK_STEPS = {Kernel.NUMPY: bank_step}
if NUMBA_IMPORT_ERROR is None:
    BANK_STEPS[Kernel.COMPILED] = bank_step_compiled


class BankStep(NamedTuple):
    """A scored sample's state, log-posterior and summary, before :meth:`SpeedBank.commit` takes them."""

    state: BankState
    last_scored: float
    log_posterior: np.ndarray
    summary: np.ndarray


class SpeedBank:
    """The library method's recursive duration estimate (see the module's description).

    Parameters
    ----------
    library : ProMPLibrary
    params : mapping
        Validated timing parameters (``speed_min``, ``speed_max``,
        ``speed_candidates``, ``speed_prior_std``, ``timing_noise``,
        ``timing_evidence``, ``timing_interval``).
    kernel : str, optional
        The library method's kernel (:func:`resolve_kernel`): a step runs as
        numpy code or as its numba twin.
    """

    def __init__(self, library: ProMPLibrary, params: Mapping, kernel: str | None = None):
        self.library = library
        self.kernel = resolve_kernel(kernel)
        self._step = BANK_STEPS[self.kernel]
        scale = library.data_scale()
        self._inverse_scale = 1.0 / scale
        self._means_by_basis = np.ascontiguousarray((library.stacked_means() / scale[:, None]).transpose(0, 2, 1))
        self._mean_durations = library.durations()[0]
        self.configure(params)
        self.reset()
        if self.kernel == Kernel.COMPILED:                    # compile, or load from numba's cache, now
            self.propose(0.0, np.zeros(library.n_dofs))

    def configure(self, params: Mapping) -> None:
        """Take new timing parameters; a change of the candidates starts the estimate over."""
        speeds = speed_candidates(params)
        changed = not hasattr(self, "speeds") or not np.array_equal(speeds, self.speeds)
        self.speeds = speeds
        step = math.log(speeds[1] / speeds[0])
        offsets = (np.arange(SUBSTEPS) - (SUBSTEPS - 1) / 2) * (step / SUBSTEPS)
        # the fine grid of log speeds log s_k - d_j, increasing along the flattened (k, j)
        log_speeds = (np.log(speeds)[:, None] - offsets[::-1][None, :]).reshape(-1)
        noise = params["timing_noise"]                                     # in ranges: samples are scaled
        log_prior = log_speed_prior(self.library, log_speeds, params["speed_prior_std"])
        # the offsets of the end candidates beyond the speed range: no hypothesis goes there
        outside = (log_speeds < math.log(speeds[0]) - 1e-12) | (log_speeds > math.log(speeds[-1]) + 1e-12)
        log_prior[:, outside] = -np.inf
        self.model = BankModel(
            candidate_durations=self._mean_durations[:, None] / speeds[None, :],
            means_by_basis=self._means_by_basis, centers=self.library.basis.centers,
            basis_variance=self.library.basis.variance, inverse_scale=self._inverse_scale, offsets=offsets,
            log_prior=log_prior, log_speeds=log_speeds,
            mean_durations=self._mean_durations, spacing=step / SUBSTEPS,
            scale_penalty=(noise / AFFINE_SCALE_PRIOR_STD) ** 2, shift_penalty=(noise / AFFINE_SHIFT_PRIOR_STD) ** 2,
            noise_floor=NOISE_PRIOR_WEIGHT * noise ** 2, prior_weight=NOISE_PRIOR_WEIGHT)
        self._spread = speed_spread(self.library, params["speed_prior_std"])
        self._interval = params["timing_interval"] * self.library.duration
        self._memory = params["timing_memory"] * self.library.duration
        self._unit = self.library.duration / params["timing_evidence"]     # seconds per unit of evidence
        if changed and hasattr(self, "_state"):
            self.reset()

    @property
    def candidate_durations(self) -> np.ndarray:
        """T_nk, (N, K)."""
        return self.model.candidate_durations

    @property
    def log_speeds(self) -> np.ndarray:
        """The fine grid of log speeds (K SUBSTEPS,) on which :attr:`log_posterior` lives."""
        return self.model.log_speeds

    @property
    def n_hypotheses(self) -> int:
        """Durations scored per scored sample, N K SUBSTEPS, whatever the number of samples seen."""
        return self.model.log_prior.size

    @property
    def duration_range(self) -> tuple[float, float]:
        """The shortest and the longest duration any hypothesis has, s."""
        durations = self._mean_durations[:, None] * np.exp(-self.log_speeds[np.isfinite(self.model.log_prior[0])])
        return float(durations.min()), float(durations.max())

    @property
    def state_size(self) -> int:
        """Numbers the estimate keeps for a movement: fixed by N, K and D, whatever the samples seen."""
        return sum(array.size for array in self._state) + self.log_posterior.size + self._summary.size

    def reset(self) -> None:
        """Forget the movement: the estimate is the prior's."""
        self._state = new_state(self.model)
        self._last_scored = None
        self.log_posterior = self.model.log_prior.copy()
        self._summary = _prior_summary(self.model)

    def propose(self, t: float, y: np.ndarray) -> BankStep | None:
        """The estimate with the sample ``y`` (D,) at ``t`` s scored, not yet taken (:meth:`commit`).

        None when less than ``timing_interval`` has passed since the last scored sample.
        """
        if self._last_scored is not None and t - self._last_scored < self._interval:
            return None
        covered = self._interval if self._last_scored is None else t - self._last_scored
        weight = max(covered, 1e-9 * self._unit) / self._unit
        next_state, log_posterior, summary = new_state(self.model), np.empty_like(self.log_posterior), \
            np.empty_like(self._summary)
        state = self._state
        if self._memory > 0:                               # the old samples' sums fade with e^(-dt / memory)
            state = BankState(*(array * math.exp(-covered / self._memory) for array in state))
        self._step(self.model, state, next_state, float(t), np.asarray(y, dtype=float), weight,
                   log_posterior, summary)
        return BankStep(next_state, float(t), log_posterior, summary)

    def commit(self, step: BankStep | None) -> None:
        """Take a proposed step (None: nothing to take)."""
        if step is not None:
            self._state, self._last_scored, self.log_posterior, self._summary = step

    def observe(self, t: float, y: np.ndarray) -> bool:
        """Score the sample now if ``timing_interval`` has passed; True if it was scored."""
        step = self.propose(t, y)
        self.commit(step)
        return step is not None

    def estimate(self, step: BankStep | None = None) -> tuple[float, float, float]:
        """(duration, its std, speed relative to the demonstrations) now, or after ``step``."""
        summary = self._summary_of(step)
        return float(summary[0]), float(summary[1]), float(summary[2])

    def primitive_weights(self, step: BankStep | None = None) -> np.ndarray:
        """Posterior probability of each primitive, (N,), now or after ``step``."""
        return self._summary_part(step, 0)

    def primitive_durations(self, step: BankStep | None = None) -> np.ndarray:
        """Each primitive's own duration estimate D_n exp(-E[log s | n]), s, (N,), now or after ``step``."""
        return self._summary_part(step, 1)

    def time_prior(self, step: BankStep | None = None) -> np.ndarray:
        """log p(n | samples) (N,): each primitive's log posterior, its time scaling marginalized, now or after
        ``step``."""
        return self._summary_part(step, 2)

    def _summary_of(self, step: BankStep | None) -> np.ndarray:
        return self._summary if step is None else step.summary

    def _summary_part(self, step: BankStep | None, part: int) -> np.ndarray:
        """Part ``part`` (N,) of the summary's per-primitive parts (see :func:`summarize`), now or after ``step``."""
        n_prims = len(self.library)
        return self._summary_of(step)[3 + part * n_prims:3 + (part + 1) * n_prims].copy()


def _prior_summary(model: BankModel) -> np.ndarray:
    """The summary of the prior alone (no sample scored)."""
    summary = np.empty(3 + 3 * model.log_prior.shape[0])
    summarize(model, model.log_prior, summary)
    return summary
