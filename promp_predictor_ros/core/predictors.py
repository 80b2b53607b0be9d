"""Online trajectory predictors: the paper's library method and the Dermy et al. baseline.

Both take one observation at a time, ``update(phase, y)``, and return a
:class:`Prediction` of the whole movement on a fixed phase grid (the horizon).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .basis import RBFBasis
from .library import ProMPLibrary
from .library_method import (
    KERNEL_VARIABLE,
    KERNELS,
    Kernel,
    LibraryArrays,
    LibraryOutput,
    LibraryState,
    resolve_kernel,
)
from .library_method.conditioning import blend, condition
from .library_method.horizon import horizon_distribution
from .parameters import PARAMETERS, Method, validate_parameters

__all__ = ["Prediction", "LibraryPredictor", "BaselinePredictor", "PREDICTORS", "make_predictor",
           "parameter_defaults", "blend", "condition", "resolve_kernel", "Kernel", "KERNEL_VARIABLE",
           "OutOfRangeError", "PHASE_LIMIT", "value_range"]


#: Largest magnitude of a phase the predictors take (a movement's phase is about [0, 1]).
PHASE_LIMIT = 1e6


class OutOfRangeError(ValueError):
    """A sample beyond the plausibility bound ``max_deviation``: refused, and the predictor is unchanged."""


@dataclass
class Prediction:
    """The predicted distribution of the movement after one observation.

    Attributes
    ----------
    phase : ndarray, shape (T,)
        The horizon grid over [0, 1].
    mean, variance : ndarray, shape (T, D)
        Predicted mean and marginal variance of the observed value (the weight
        uncertainty plus the observation noise, as Sigma_t of Eq. 16).
    observed_phase : float
        Phase of the last observation, t_k.
    n_observations : int
        Observations of this movement so far.
    primitive_names : tuple of str
    contributions : ndarray, shape (N,)
        d_n of Eq. 12 (library method); one-hot on the chosen primitive (baseline).
    scale, shift : ndarray, shape (N, D)
        u_n and v_n of Eq. 8 per DoF (library method); ones and zeros (baseline).
    chosen : int or None
        Index of the primitive the baseline conditioned; None for the library method.
    weight_mean : ndarray, shape (D, M)
        Mean of the predicted weights.
    weight_covariance : ndarray, shape (D, M, M)
        Per-DoF blocks of the predicted weight covariance.
    observation_variance : ndarray, shape (D,)
        Observation noise variance per DoF, included in ``variance``.
    basis : RBFBasis
    """

    phase: np.ndarray
    mean: np.ndarray
    variance: np.ndarray
    observed_phase: float
    n_observations: int
    primitive_names: tuple
    contributions: np.ndarray
    scale: np.ndarray
    shift: np.ndarray
    chosen: int | None
    weight_mean: np.ndarray
    weight_covariance: np.ndarray
    observation_variance: np.ndarray
    basis: RBFBasis

    def evaluate(self, phase) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance (each (T, D)) at arbitrary phases."""
        psi = self.basis(phase)
        mean = psi @ self.weight_mean.T
        variance = np.einsum("tm,dmk,tk->td", psi, self.weight_covariance, psi)
        return mean, variance + self.observation_variance


def value_range(library: ProMPLibrary) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest value (each (D,)) of each DoF over the primitives' mean trajectories.

    Their difference is the range :meth:`ProMPLibrary.data_scale` measures (on the same phase grid).
    """
    psi = library.basis(np.linspace(0.0, 1.0, 201))
    trajectories = np.einsum("tm,ndm->ntd", psi, library.stacked_means())
    return trajectories.min(axis=(0, 1)), trajectories.max(axis=(0, 1))


class _OnlinePredictor:
    """What both predictors share: parameters, input checks and the horizon grid.

    A sample is checked before anything changes, and an update either succeeds
    or leaves the predictor exactly as it was (its state, ``last_phase`` and
    ``n_observations``): a refused sample or a failed update changes nothing.
    """

    method: Method

    def __init__(self, library: ProMPLibrary, **params):
        if not isinstance(library, ProMPLibrary):
            raise TypeError(f"library must be a ProMPLibrary, got {type(library).__name__}")
        self.library = library
        self.basis = library.basis
        self.params = validate_parameters(self.method, params)
        self._scale = library.data_scale()
        self._value_range = value_range(library)
        self._means = library.stacked_means()                      # (N, D, M)
        self._names = library.names
        self._n_dofs = library.n_dofs
        self._phases_shape = (len(library),)
        self._no_time_prior = np.zeros(len(library))
        self._apply_parameters()
        self.reset()

    @property
    def n_dofs(self) -> int:
        return self._n_dofs

    def configure(self, **params) -> None:
        """Change parameters; all are checked first, and none changes if one is invalid.

        The movement under way goes on with the new values. ``calibration`` cannot be switched on here: the
        calibration layer wraps the predictor (:func:`make_predictor` with ``calibration=True``).
        """
        merged = validate_parameters(self.method, params, self.params)
        if merged["calibration"] and not self.params["calibration"]:
            raise ValueError("parameter 'calibration' cannot be switched on in a raw predictor: build it with "
                             "make_predictor(..., calibration=True)")
        self.params = merged
        self._apply_parameters()

    def _apply_parameters(self) -> None:
        self.horizon_phase = np.linspace(0.0, 1.0, self.params["horizon"])
        self._horizon_basis = self.basis(self.horizon_phase)      # (T, M)
        self._observation_variance = (self.params["observation_noise"] * self._scale) ** 2
        # The plausibility bound: the library's values widened by max_deviation ranges on either side
        margin = self.params["max_deviation"] * self._scale
        lowest, highest = self._value_range
        self._lowest_sample, self._highest_sample = lowest - margin, highest + margin

    def _check_sample(self, phase, y) -> tuple[float, np.ndarray]:
        try:
            phase = float(phase)
        except (TypeError, ValueError):
            raise ValueError(f"phase must be a number, got {phase!r}") from None
        if not math.isfinite(phase):
            raise ValueError(f"phase must be finite, got {phase}")
        if abs(phase) > PHASE_LIMIT:
            raise ValueError(f"phase must be within +-{PHASE_LIMIT:g}, got {phase:g}")
        y = self._check_values(y)
        if self.last_phase is not None and phase < self.last_phase:
            raise ValueError(f"phase went backwards: {phase:.6g} after {self.last_phase:.6g} "
                             "(call reset() to start a new movement)")
        return phase, y

    def _check_values(self, y) -> np.ndarray:
        """The observation ``y`` as a (D,) array, checked as :meth:`_check_sample` checks it."""
        y = np.asarray(y, dtype=float).reshape(-1)
        if y.size != self._n_dofs:
            raise ValueError(f"observation has {y.size} values, the library has {self.n_dofs} DoFs "
                             f"({', '.join(self.library.dof_names)})")
        if not ((y >= self._lowest_sample) & (y <= self._highest_sample)).all():   # also False for NaN
            if not np.isfinite(y).all():
                raise ValueError(f"observation contains NaN or Inf: {y.tolist()}")
            raise self._out_of_range(y)
        return y

    def _out_of_range(self, y) -> OutOfRangeError:
        d = int(np.flatnonzero((y < self._lowest_sample) | (y > self._highest_sample))[0])
        lowest, highest = (bound[d] for bound in self._value_range)
        return OutOfRangeError(
            f"observation of DoF {d} ({self.library.dof_names[d]!r}) is {y[d]:.6g}, more than max_deviation="
            f"{self.params['max_deviation']:g} ranges ({self._scale[d]:.6g}) outside the library's values "
            f"[{lowest:.6g}, {highest:.6g}] of that DoF: the bound is "
            f"[{self._lowest_sample[d]:.6g}, {self._highest_sample[d]:.6g}]")

    def _horizon(self, weight_mean, weight_blocks) -> tuple[np.ndarray, np.ndarray]:
        """Mean and variance (each (T, D)) on the horizon grid of the weight distribution."""
        return horizon_distribution(self._horizon_basis, self._observation_variance, weight_mean, weight_blocks)

    def _prediction(self, mean, variance, weight_mean, weight_blocks, contributions, scale, shift,
                    chosen) -> Prediction:
        return Prediction(
            phase=self.horizon_phase, mean=mean, variance=variance,
            observed_phase=self.last_phase, n_observations=self.n_observations,
            primitive_names=self._names, contributions=contributions,
            scale=scale, shift=shift, chosen=chosen, weight_mean=weight_mean,
            weight_covariance=weight_blocks, observation_variance=self._observation_variance,
            basis=self.basis)


class LibraryPredictor(_OnlinePredictor):
    """The paper's method (Oikonomou et al. 2024, Sec. III B-F).

    After each observation: RLS with forgetting updates the observed
    trajectory's weights (Eq. 5); confidence and approach coefficients weigh
    them (Eqs. 6-7); every primitive is fitted by a scale and a shift per DoF
    with a recursive least squares (Eqs. 8-9); Bayes' rule gives each fitted
    primitive's contribution (Eqs. 10-12); the blend (Eqs. 13-14) is
    conditioned on the recent target values and on the last observation (Eq. 15).

    Choices where the paper is silent:

    * forgetting is per 1 % of phase (``PHASE_UNIT``), and each step's fit rows
      are weighted by the phase they cover, so the result does not depend on the
      sample rate; the fit starts from u = 1, v = 0 with unit prior information;
    * Eqs. 11 and 15 use the observed trajectory's value at c_m, Psi(c_m) w-hat
      (what w-hat_m stands for in the normalized basis);
    * for D > 1 every DoF has its own target weights and (u, v); the evidence
      for a primitive at center m is the product over DoFs of the per-DoF
      likelihoods (their log-likelihoods add), so one set of contributions d_n
      blends all DoFs; the blend and the conditioning use each DoF's block of
      Sigma_w (every DoF is observed at every sample);
    * noise parameters are fractions of each DoF's range in the library
      (:meth:`ProMPLibrary.data_scale`), and the scale-penalty row of Eq. 8 is
      multiplied by that range, so one set of defaults serves radians and millimetres.

    Changes to the method as printed (each measured in docs/method.md; the paper's
    version is ``scale_penalty_target=0``, ``scale_prior_std`` and
    ``shift_prior_std`` at their upper bound, which make the prior uniform):

    * the soft constraint of Eq. 8 pulls u_n toward ``scale_penalty_target``
      (default 1, "not scaled") rather than toward 0;
    * Eq. 10's prior p(X'_n) is a Gaussian on (u_n - 1, v_n) instead of
      uniform, so a primitive that needs less transforming is preferred;
    * Eq. 12 sums the evidence of the centers already reached (c_m <= t_k).
    """

    method = Method.LIBRARY

    def __init__(self, library: ProMPLibrary, kernel: str | None = None, **params):
        self.kernel = resolve_kernel(kernel)
        self._kernel = KERNELS[self.kernel]
        self._arrays = LibraryArrays(library)
        super().__init__(library, **params)
        if self.kernel == Kernel.COMPILED:                        # compile, or load from numba's cache, now
            try:
                self._run_update(np.zeros(len(library)), np.zeros(len(library)), np.zeros(len(library)),
                                 np.zeros(self.n_dofs))
            except (ArithmeticError, np.linalg.LinAlgError):
                pass         # compiled all the same: the library's numbers fail an update, and each will say so
            self.reset()

    def _apply_parameters(self) -> None:
        super()._apply_parameters()
        self._model_fields = tuple(self._arrays.model(self.params, self._horizon_basis,
                                                         self._observation_variance))
        self._settings_fields = tuple(self._arrays.settings(self.params))

    def reset(self) -> None:
        """Forget the movement so far: the next update starts a new one."""
        self.last_phase = None
        self._last_phases = None
        self.n_observations = 0
        self._state = self._arrays.new_state()
        self._state_fields = tuple(self._state)

    @property
    def state(self) -> LibraryState:
        """A copy of the movement's state (the RLS of Eq. 5, the confidence sums of Eq. 6, the fit of Eq. 8)."""
        return LibraryState(*(array.copy() for array in self._state))

    @property
    def target_weights(self) -> np.ndarray:
        """The online estimate w-hat of the observed trajectory's weights (Eq. 5), shape (D, M).

        That of the first primitive's time axis: in the known-phase mode (:meth:`update`) every primitive's
        is the same; :attr:`state` holds each primitive's (N, D, M).
        """
        return self._state.target_weights[0].copy()

    def update(self, phase, y) -> Prediction:
        """Feed one observation ``y`` (D,) at ``phase`` and return the new prediction.

        Raises ValueError for a sample it refuses (:class:`OutOfRangeError` beyond ``max_deviation``),
        FloatingPointError if the update gives non-finite values, and LinAlgError (a ValueError) if the
        library's covariances are not positive semi-definite; whatever it raises, nothing changes.
        """
        last_phase = self.last_phase
        if self._last_phases is not None:             # after update_phases: not before any primitive's
            self.last_phase = float(self._last_phases.max())
        try:
            phase, y = self._check_sample(phase, y)
        finally:
            self.last_phase = last_phase
        return self._update(np.full(len(self.library), phase), np.zeros(len(self.library)), y)

    def update_phases(self, phases, y, time_prior=None) -> Prediction:
        """Feed ``y`` (D,) at each primitive's own phase ``phases`` (N,): each is fitted and weighed at its
        own time scaling, and the blend is in time (its ``observed_phase`` is sum_n d_n z_n).

        ``time_prior`` (N,): the log prior density of each primitive's time scaling, added to p(X'_n) of
        Eq. 10 (default 0 for all).

        ``update(phase, y)`` is this with every phase the same. Each phase is checked as :meth:`update`
        checks it, against that primitive's last phase; whatever it raises, nothing changes.
        """
        y = self._check_values(y)
        phases = np.array(phases, dtype=float).reshape(-1)
        if phases.shape != self._phases_shape:
            raise ValueError(f"phases has {phases.size} values, the library has {len(self.library)} primitives")
        # Within +-PHASE_LIMIT and not behind the last phases (themselves within it), in one pass (NaN fails it)
        lowest = -PHASE_LIMIT if self._last_phases is None else self._last_phases
        if not ((phases >= lowest) & (phases <= PHASE_LIMIT)).all():
            self._raise_for_phases(phases)
        time_prior = self._no_time_prior if time_prior is None else np.array(time_prior, dtype=float).reshape(-1)
        if time_prior.shape != phases.shape or not math.isfinite(time_prior.sum()):
            raise ValueError(f"time_prior must be {len(phases)} finite values, got {time_prior.tolist()}")
        return self._update(phases, time_prior, y)

    def _raise_for_phases(self, phases) -> None:
        """The error for ``phases`` that are not finite, beyond +-PHASE_LIMIT or behind the last phases."""
        if not (np.abs(phases) <= PHASE_LIMIT).all():                    # also False for NaN
            raise ValueError(f"phases must be finite and within +-{PHASE_LIMIT:g}, got {phases.tolist()}")
        n = int(np.flatnonzero(phases < self._last_phases)[0])
        raise ValueError(f"phase of primitive {self._names[n]!r} went backwards: {phases[n]:.6g} after "
                         f"{self._last_phases[n]:.6g} (call reset() to start a new movement)")

    def _update(self, phases, time_prior, y) -> Prediction:
        steps = np.zeros_like(phases) if self._last_phases is None else phases - self._last_phases
        output = self._run_update(phases, steps, time_prior, y)
        self.last_phase = float(output.phase[0])
        self._last_phases = phases
        self.n_observations += 1
        return self._prediction(output.horizon_mean, output.horizon_variance, output.weight_mean,
                                output.weight_covariance, output.contributions, output.scale, output.shift, None)

    def _run_update(self, phases, steps, time_prior, y) -> LibraryOutput:
        """The kernel's update, which changes the state only if it succeeds."""
        output = self._arrays.new_output(len(self.horizon_phase))
        if not self._kernel.update_from_fields(self._model_fields, self._settings_fields, self._state_fields,
                                               tuple(output), phases, steps, time_prior, y):
            raise FloatingPointError(f"the update at phase {phases.max():.6g} gave non-finite values and was not "
                                     "applied")
        return output


class BaselinePredictor(_OnlinePredictor):
    """Dermy et al. 2017 as the paper's Sec. IV-A uses it.

    After every observation, from scratch: the primitive with the highest
    likelihood of all observations so far (each sample scored under the
    primitive's marginal at its phase plus observation noise, samples taken as
    independent, as Dermy et al. do), conditioned on all of them (Eq. 2) over
    the full D*M weight covariance. Eq. 2 is applied in its information form,
    the same posterior as stacking every observation as a via-point in the
    gain form, so its cost grows with the number of samples as the original's.

    A library trained from few demonstrations, or read from a file, can have a
    Sigma_w so nearly singular that its computed inverse is not positive
    definite. Where Sigma_w, with each DoF's weights in units of the DoF's range,
    has eigenvalues below ``MIN_EIGENVALUE_RATIO`` of its largest, Sigma_w^-1 is
    taken from its eigendecomposition with those raised to that bound (for any
    other, the plain inverse): every precision is then positive definite with a
    bounded condition number in those units, and the posterior covariance
    (L L^T)^-1 is positive semi-definite by construction.
    """

    method = Method.BASELINE
    #: The baseline has only its numpy code (its cost is the point of the comparison).
    kernel = Kernel.NUMPY
    #: Eigenvalues of each primitive's scaled Sigma_w below this fraction of its largest are raised to it.
    MIN_EIGENVALUE_RATIO = 1e-12

    def __init__(self, library: ProMPLibrary, **params):
        self._precisions = _bounded_precisions(library, self.MIN_EIGENVALUE_RATIO)   # Sigma_w^-1 per primitive
        self._blocks = library.stacked_block_covariances()
        super().__init__(library, **params)

    def reset(self) -> None:
        """Forget the movement so far: the next update starts a new one."""
        self.last_phase = None
        self.n_observations = 0
        self._phases = np.empty(64)
        self._values = np.empty((64, self.n_dofs))

    def update(self, phase, y) -> Prediction:
        """Feed one observation ``y`` (D,) at ``phase`` and return the new prediction.

        Raises ValueError for a sample it refuses (:class:`OutOfRangeError` beyond ``max_deviation``)
        and FloatingPointError if the update gives non-finite values; either way nothing changes.
        """
        phase, y = self._check_sample(phase, y)
        k = self.n_observations
        if k == len(self._phases):                  # more room; the observations so far stay as they are
            self._phases = np.concatenate([self._phases, np.empty(k)])
            self._values = np.concatenate([self._values, np.empty((k, self.n_dofs))])
        # Written past the movement's observations, which count it only once the update has succeeded
        self._phases[k], self._values[k] = phase, y
        result = self._condition(self._phases[:k + 1], self._values[:k + 1])
        self.last_phase, self.n_observations = phase, k + 1
        return self._prediction(*result)

    def condition_history(self, phases, values) -> Prediction:
        """Start a new movement with the observations ``values`` (k, D) at ``phases`` (k,), in one call.

        The same prediction and state as :meth:`reset` followed by :meth:`update` on each sample in turn,
        at the cost of one update (O(k)) instead of k of them (O(k^2)). Every sample is checked first, as
        :meth:`update` checks it; whatever it raises, nothing changes.
        """
        phases, values = self._check_history(phases, values)
        capacity = max(64, len(phases))
        stored_phases, stored_values = np.empty(capacity), np.empty((capacity, self.n_dofs))
        stored_phases[:len(phases)], stored_values[:len(phases)] = phases, values
        result = self._condition(phases, values)
        self._phases, self._values = stored_phases, stored_values
        self.last_phase, self.n_observations = float(phases[-1]), len(phases)
        return self._prediction(*result)

    def _check_history(self, phases, values) -> tuple[np.ndarray, np.ndarray]:
        """``phases`` (k,) and ``values`` (k, D), k >= 1, each sample checked as :meth:`update` checks it."""
        phases = np.asarray(phases, dtype=float).reshape(-1)
        values = np.asarray(values, dtype=float)
        if len(phases) == 0 or values.shape != (len(phases), self.n_dofs):
            raise ValueError(f"a history needs k >= 1 phases and values of shape (k, {self.n_dofs}), got "
                             f"{len(phases)} phases and values of shape {values.shape}")
        if not np.isfinite(phases).all():
            raise ValueError(f"phase must be finite, got {phases[~np.isfinite(phases)][0]}")
        if np.abs(phases).max() > PHASE_LIMIT:
            raise ValueError(f"phase must be within +-{PHASE_LIMIT:g}, got {phases[np.abs(phases) > PHASE_LIMIT][0]:g}")
        backwards = np.flatnonzero(np.diff(phases) < 0)
        if backwards.size:
            i = int(backwards[0]) + 1
            raise ValueError(f"phase went backwards: {phases[i]:.6g} after {phases[i - 1]:.6g} (sample {i})")
        inside = ((values >= self._lowest_sample) & (values <= self._highest_sample)).all(axis=1)
        if not inside.all():                                                # also False for NaN
            y = values[int(np.flatnonzero(~inside)[0])]
            if not np.isfinite(y).all():
                raise ValueError(f"observation contains NaN or Inf: {y.tolist()}")
            raise self._out_of_range(y)
        return phases, values

    def _condition(self, phases, values) -> tuple:
        """The arguments of :meth:`_prediction` from all observations ``values`` (k, D) at ``phases`` (k,).

        Changes nothing; raises FloatingPointError if the result is not finite.
        """
        psi = self.basis(phases)                                     # (k, M)

        # Recognition: log-likelihood of every observation under every primitive.
        mean = np.einsum("tm,ndm->ntd", psi, self._means)
        variance = np.einsum("tm,ndml,tl->ntd", psi, self._blocks, psi) + self._observation_variance
        log_likelihood = -0.5 * (np.log(2 * np.pi * variance) + (values - mean) ** 2 / variance).sum(axis=(1, 2))
        chosen = int(np.argmax(log_likelihood))

        # Eq. 2 on all observations, information form:
        # Sigma^-1 = Sigma_w^-1 + H^T Sigma_y^-1 H, mu = Sigma (Sigma_w^-1 mu_w + H^T Sigma_y^-1 y).
        n_dofs, n_basis = self._means.shape[1:]
        gram = psi.T @ psi
        precision = self._precisions[chosen].copy()
        information = self._precisions[chosen] @ self._means[chosen].reshape(-1)
        for d in range(n_dofs):
            block = slice(d * n_basis, (d + 1) * n_basis)
            precision[block, block] += gram / self._observation_variance[d]
            information[block] += psi.T @ values[:, d] / self._observation_variance[d]
        covariance = _cholesky_inverse(np.linalg.cholesky(precision))
        weight_mean = (covariance @ information).reshape(n_dofs, n_basis)
        blocks = covariance.reshape(n_dofs, n_basis, n_dofs, n_basis)[np.arange(n_dofs), :, np.arange(n_dofs), :]
        horizon_mean, horizon_variance = self._horizon(weight_mean, blocks)
        if not (np.isfinite(horizon_mean).all() and np.isfinite(horizon_variance).all()
                and np.isfinite(blocks).all()):
            raise FloatingPointError(f"the update at phase {phases[-1]:.6g} gave non-finite values and was not "
                                     "applied")
        n_prims = len(self.library)
        contributions = np.zeros(n_prims)
        contributions[chosen] = 1.0
        return (horizon_mean, horizon_variance, weight_mean, blocks, contributions,
                np.ones((n_prims, n_dofs)), np.zeros((n_prims, n_dofs)), chosen)


def _bounded_precisions(library: ProMPLibrary, ratio: float) -> np.ndarray:
    """Sigma_w^-1 of every primitive (N, D*M, D*M), its eigenvalues bounded as the baseline's docstring says."""
    unit = np.repeat(library.data_scale(), library.basis.n_basis)           # each weight's DoF range
    precisions = []
    for primitive in library.primitives:
        eigenvalues, vectors = np.linalg.eigh(primitive.covariance / np.outer(unit, unit))
        if not eigenvalues[-1] > 0:
            raise ValueError(f"primitive {primitive.name!r}: the weight covariance has no positive eigenvalue")
        if eigenvalues[0] >= ratio * eigenvalues[-1]:
            precisions.append(np.linalg.inv(primitive.covariance))
        else:
            floored = np.maximum(eigenvalues, ratio * eigenvalues[-1])
            precisions.append(((vectors / floored) @ vectors.T) / np.outer(unit, unit))
    return np.stack(precisions)


def _cholesky_inverse(factor):
    """Inverse of L L^T from its Cholesky factor L."""
    inverse_factor = np.linalg.solve(factor, np.eye(len(factor)))
    return inverse_factor.T @ inverse_factor


PREDICTORS = {Method.LIBRARY: LibraryPredictor, Method.BASELINE: BaselinePredictor}

def make_predictor(method: str, library: ProMPLibrary, kernel: str | None = None, **params):
    """Build the predictor for ``method`` ('library' or 'baseline') with ``params``.

    ``kernel`` (see :func:`resolve_kernel`) applies to the library method; the
    baseline always runs in numpy. With ``calibration`` on, the predictor comes
    wrapped in a :class:`~.calibration.CalibratedPredictor`; off (the default),
    it is the method as published.
    """
    if method not in PREDICTORS:
        raise ValueError(f"unknown method {method!r} (use one of: {', '.join(PREDICTORS)})")
    if method == Method.LIBRARY:
        predictor = LibraryPredictor(library, kernel=kernel, **params)
    else:
        predictor = PREDICTORS[method](library, **params)
    if not predictor.params["calibration"]:
        return predictor
    from .calibration import CalibratedPredictor  # it builds on this module's Prediction

    return CalibratedPredictor(predictor)


def parameter_defaults(method: str) -> Mapping:
    """Default value of every parameter of ``method``."""
    return {spec.name: spec.default for spec in PARAMETERS[method]}
