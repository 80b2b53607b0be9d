"""A recursive calibration layer over either predictor: it rescales the predicted variance, never the mean.

Every new sample tests what earlier predictions of the same movement said about
it. :class:`CalibratedPredictor` keeps the raw predictions made every
:data:`SNAPSHOT_SPACING` of phase (from :data:`FIRST_SNAPSHOT_PHASE` on, over
the last :data:`MAX_LEAD`), on their horizon grid. When a sample y arrives at
phase z it reads, from each kept prediction made at phase a, the mean m and the
variance v at z: an innovation e = y - m at the lead l = z - a.

The model: the raw variance is off by a factor per DoF d that grows linearly
with the lead,

    v_cal(l) = F_d(l) v,    F_d(l) = a_d (1 + g l),

with g one of :data:`GROWTH_RATES`. For each rate g_j the level a_jd is the
mean of the standardized squared innovations, with forgetting and a pull toward
1 (the raw variance):

    N_jd <- f N_jd + w sum_innovations e^2 / (v (1 + g_j l)),
    W    <- f W    + w (number of innovations),
    a_jd = (N_jd + p) / (W + p),

with w the sample's phase step in units of PHASE_UNIT (so that the sample rate
does not matter), f = ``calibration_forgetting`` ** w and p =
``calibration_prior_weight``. The rate in use is the one whose bands have
predicted the innovations best so far: each new sample's innovations are
scored by their Gaussian log-likelihood under each rate's current levels, and
the scores summed with the same forgetting (a prequential score). Before any
evidence the bands are the raw ones (a = 1, g = 0).

The prediction returned after the sample has variance v_cal at every phase
(lead from the sample; phases already observed take lead 0); the mean and all
else are the raw prediction's. The per-sample cost is O((J K + T) D) for J rates,
K = MAX_LEAD / SNAPSHOT_SPACING kept predictions, horizon T and D DoFs, however
many samples came before; :meth:`CalibratedPredictor.reset` (a new movement)
starts the statistics over.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .parameters import PHASE_UNIT, validate_parameters
from .predictors import Prediction

#: Phase between the predictions kept to test later samples against.
SNAPSHOT_SPACING = 0.02
#: Predictions made before this phase are not kept: with so little of the movement seen they are mostly the
#: library's prior, and their errors say little about the predictions made later.
FIRST_SNAPSHOT_PHASE = 0.1
#: The longest lead at which a kept prediction is tested.
MAX_LEAD = 0.5
#: The growth rates g (per unit of phase ahead) among which the calibration chooses.
GROWTH_RATES = (0.0, 1.0, 3.0, 10.0, 30.0)
#: Bounds of the level a: the band's variance shrinks or widens at most this much.
LEVEL_BOUNDS = (1e-3, 1e6)

_N_SNAPSHOTS = int(round(MAX_LEAD / SNAPSHOT_SPACING)) + 1


def calibrated_variance(variance, level, growth: float, lead) -> np.ndarray:
    """a (1 + g l) v for variances v (T, D), levels a (D,) and leads l (T,) (negative leads count as 0)."""
    return variance * (level * (1.0 + growth * np.maximum(np.asarray(lead, dtype=float), 0.0))[:, None])


@dataclass
class CalibratedPrediction(Prediction):
    """A :class:`Prediction` with calibrated variance (see :func:`calibrated_variance`).

    Attributes
    ----------
    raw : Prediction
        The predictor's own prediction (the same mean, the raw variance).
    level : ndarray, shape (D,)
        a_d: the variance factor at lead 0.
    growth : float
        g: the factor's growth per unit of phase ahead of ``observed_phase``.
    """

    raw: Prediction | None = None
    level: np.ndarray | None = None
    growth: float = 0.0

    def evaluate(self, phase) -> tuple[np.ndarray, np.ndarray]:
        """Mean and calibrated variance (each (T, D)) at arbitrary phases."""
        mean, variance = self.raw.evaluate(phase)
        lead = np.asarray(phase, dtype=float).reshape(-1) - self.observed_phase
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
    growth_rates : sequence of float
        The rates g to choose among (default :data:`GROWTH_RATES`; one rate fixes it).

    Everything else the wrapped predictor has (``library``, ``kernel``,
    ``target_weights``, ...) is reachable on this object too.
    """

    def __init__(self, predictor, growth_rates=GROWTH_RATES):
        if not predictor.params["calibration"]:
            raise ValueError("wrap a predictor built with calibration=True (make_predictor does)")
        self.predictor = predictor
        self.enabled = True
        self._rates = np.asarray(growth_rates, dtype=float)
        if self._rates.ndim != 1 or not self._rates.size or np.any(self._rates < 0) or not np.all(
                np.isfinite(self._rates)):
            raise ValueError(f"growth_rates must be finite rates >= 0, got {growth_rates!r}")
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
        self._evidence = 0.0                                     # W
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
        if previous_phase is not None:
            self._learn(phase, np.asarray(y, dtype=float).reshape(-1), (phase - previous_phase) / PHASE_UNIT)
        if phase >= FIRST_SNAPSHOT_PHASE and phase - self._last_snapshot >= SNAPSHOT_SPACING * (1.0 - 1e-9):
            self._take_snapshot(raw)
        if not self.enabled:
            return raw
        values = {name: getattr(raw, name) for name in _PREDICTION_FIELDS}
        level, growth = self.level, self.growth
        values["variance"] = calibrated_variance(raw.variance, level, growth, raw.phase - phase)
        return CalibratedPrediction(**values, raw=raw, level=level, growth=growth)

    def _learn(self, phase: float, y: np.ndarray, weight: float) -> None:
        grid = self.predictor.horizon_phase
        if weight <= 0.0 or phase > grid[-1]:
            return
        lead = phase - self._snapshot_phase
        tested = lead <= MAX_LEAD                               # False for empty (NaN) slots
        count = int(np.count_nonzero(tested))
        if count == 0:
            return
        # Every kept prediction shares the horizon grid: one interpolation index for all of them (empty slots
        # hold a mean 0 and a variance 1 and are left out below).
        index = min(int(np.searchsorted(grid, phase, side="right")) - 1, len(grid) - 2)
        upper = (phase - grid[index]) / (grid[index + 1] - grid[index])
        mean = self._snapshot_mean[:, index] * (1.0 - upper) + self._snapshot_mean[:, index + 1] * upper
        variance = self._snapshot_variance[:, index] * (1.0 - upper) + self._snapshot_variance[:, index + 1] * upper
        standardized = (y - mean) ** 2 / variance                                      # e^2 / v, (K, D)
        shape = 1.0 + self._rates[:, None] * np.where(tested, lead, 0.0)               # (J, K)
        shaped = (tested / shape) @ standardized                                       # sum_k e^2 / (v shape)
        log_shape = np.log(shape) @ tested                                             # sum_k log shape

        decay = self._forgetting ** weight
        # Score each rate's current levels on these innovations before learning from them:
        # the Gaussian log-likelihood -1/2 sum_k,d [log(a_jd shape_jk) + e^2 / (v a_jd shape_jk)].
        levels = self._levels
        log_likelihood = -0.5 * (len(y) * log_shape + count * np.log(levels).sum(axis=1)
                                 + (shaped / levels).sum(axis=1))
        self._scores = decay * self._scores + weight * log_likelihood
        self._error_sums = decay * self._error_sums + weight * shaped
        self._evidence = decay * self._evidence + weight * count
        evidence = self._evidence + self._prior_weight
        if evidence > 0.0:
            np.clip((self._error_sums + self._prior_weight) / evidence, *LEVEL_BOUNDS, out=self._levels)
        self._rate = int(np.argmax(self._scores))

    def _take_snapshot(self, raw: Prediction) -> None:
        slot = self._next_slot
        self._snapshot_phase[slot] = raw.observed_phase
        self._snapshot_mean[slot] = raw.mean
        self._snapshot_variance[slot] = raw.variance
        self._next_slot = (slot + 1) % _N_SNAPSHOTS
        self._last_snapshot = raw.observed_phase
