"""Online library growth (issue 14): at the end of a movement, add it as a primitive, merge it, or ignore it.

Nothing here runs inside a sample's update. A :class:`MovementRecorder` keeps the samples (and
the contributions d_n) of the movement under way; when it ends, :func:`decide` weighs the
evidence of the whole movement and :class:`Learner` applies the decision in mode ``auto``
(:meth:`~.library.ProMPLibrary.add_demonstration`), or only reports it in mode ``suggest``.

The decision (docs/learning.md):

1. ``ignored`` when the movement is too short (fewer samples than basis functions, or a duration
   below ``learning_min_duration`` times the library's mean duration), too noisy (the RMS
   residual of its own Eq. 1 fit above ``learning_max_residual`` of the library's range), or
   lost too many samples (dropped ones above ``learning_max_dropped`` of the samples).
2. Otherwise its novelty against every primitive decides: Table I's n_d over the
   time-normalized movement, relative to the library's range, divided by sqrt(1 + 1/n) for a
   primitive of n demonstrations (the distance to the shape rather than to the estimate of its
   mean: a new execution is sqrt(2) times farther from a single demonstration than from the
   shape's mean), ``n_d_shape``. ``merged`` into the nearest primitive when that is at most
   ``learning_merge_distance``, or when it is a distinct match: below :data:`DISTINCT_MATCH_REACH`
   times ``learning_add_distance`` and at most ``learning_distinct_ratio`` times the novelty of the
   second nearest primitive (a repetition of a shape whose own spread is wider than the distances
   assume, such as a movement learnt from one demonstration); ``added`` as a new primitive when it
   is at least ``learning_add_distance`` (and the library has fewer than ``max_primitives``);
   ``ignored`` between the two (ambiguous) and when the library is full.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np

from .library import MAX_PRIMITIVES, ProMPLibrary
from .metrics import novelty
from .parameters import ParameterSpec, merge_validated
from .promp import demo_phase, fit_weights


class LearningMode(StrEnum):
    """What happens at the end of a movement."""

    OFF = "off"                   #: nothing is decided
    SUGGEST = "suggest"           #: the decision is reported, the library does not change
    AUTO = "auto"                 #: the decision is applied; the next movement sees the grown library


class Verdict(StrEnum):
    """The decision about one movement."""

    ADDED = "added"
    MERGED = "merged"
    IGNORED = "ignored"


class IgnoredBecause(StrEnum):
    """Why a movement was ignored."""

    TOO_SHORT = "too_short"
    TOO_NOISY = "too_noisy"
    DROPPED_SAMPLES = "dropped_samples"
    AMBIGUOUS = "ambiguous"
    LIBRARY_FULL = "library_full"


#: Fraction of the library's range the novelty n_d (Table I) of the observation noise counts with (its n_m).
NOVELTY_OBSERVATION_NOISE = 0.01
#: Names of added primitives: this prefix and a number.
LEARNED_PREFIX = "learned_"
#: A distinct match (merged although above ``learning_merge_distance``) is nearer than this times
#: ``learning_add_distance``: farther, a movement is novel however far the other primitives are.
DISTINCT_MATCH_REACH = 1.5

LEARNING_PARAMETERS = (
    ParameterSpec("learning_merge_distance", 0.05, 0.0, 10.0,
                  "merged into the nearest primitive when its novelty (mean distance over the time-normalized "
                  "movement, fraction of the library's range, over sqrt(1 + 1/n_demos)) is at most this"),
    ParameterSpec("learning_add_distance", 0.06, 0.0, 10.0,
                  "added as a new primitive when the nearest primitive's novelty is at least this "
                  "(between the two: ignored as ambiguous); not below learning_merge_distance"),
    ParameterSpec("learning_distinct_ratio", 0.5, 0.0, 1.0,
                  "also merged into the nearest primitive when its novelty is at most this times the second "
                  "nearest's (and below 1.5 times learning_add_distance): a distinct match; 0: never"),
    ParameterSpec("learning_min_duration", 0.3, 0.0, 100.0,
                  "ignored when shorter than this times the library's mean duration"),
    ParameterSpec("learning_max_residual", 0.05, 0.0, 10.0,
                  "ignored when the RMS residual of the movement's own weight fit (Eq. 1) is above this "
                  "fraction of the library's range"),
    ParameterSpec("learning_max_dropped", 0.05, 0.0, 1.0,
                  "ignored when more than this fraction of the movement's samples was dropped"),
    ParameterSpec("max_primitives", 20, 1, MAX_PRIMITIVES,
                  "largest library learning grows (further novel movements are ignored)", integer=True),
)
LEARNING_DEFAULTS = {spec.name: spec.default for spec in LEARNING_PARAMETERS}
_SPECS = {spec.name: spec for spec in LEARNING_PARAMETERS}


def learning_parameters(values=None, base=None) -> dict:
    """The learning parameters: ``values`` over ``base`` (default the defaults), each checked against its range.

    Raises
    ------
    ValueError
        Naming the parameter and its range; an unknown name; an add distance below the merge distance.
    """
    merged = merge_validated(_SPECS, values or {}, base or LEARNING_DEFAULTS,
                             f"unknown learning parameter '{{name}}' (known: {', '.join(_SPECS)})")
    if merged["learning_add_distance"] < merged["learning_merge_distance"]:
        raise ValueError(f"parameter 'learning_add_distance' ({merged['learning_add_distance']:g}) must not be "
                         f"below learning_merge_distance ({merged['learning_merge_distance']:g})")
    return merged


def learning_mode(value) -> LearningMode:
    if value not in tuple(LearningMode):
        raise ValueError(f"parameter 'learning' must be one of {', '.join(LearningMode)}, got {value!r}")
    return LearningMode(value)


# ------------------------------------------------------------------ movements
@dataclass
class Movement:
    """One finished movement: what the predictor was fed, and what it made of it.

    Attributes
    ----------
    stamps : ndarray, shape (T,)
        Seconds, increasing.
    values : ndarray, shape (T, D)
    contributions : ndarray, shape (T, N), or None
        d_n after each sample (library method).
    dropped : int
        Samples dropped while it was under way.
    ended : str
        Why it ended (the session's end reason, ``reset``, ``end_of_data``).
    """

    stamps: np.ndarray
    values: np.ndarray
    contributions: np.ndarray | None = None
    dropped: int = 0
    ended: str = ""

    @property
    def duration(self) -> float:
        return float(self.stamps[-1] - self.stamps[0]) if len(self.stamps) > 1 else 0.0

    def trimmed(self, rest_speed: float | None) -> Movement:
        """The movement without the rest at either end: the samples before the first and after the last step
        faster than ``rest_speed`` (units/s); its first sample alone when it never moves that fast; unchanged
        for None."""
        if rest_speed is None or len(self.stamps) < 2:
            return self
        steps = np.linalg.norm(np.diff(self.values, axis=0), axis=1) / np.diff(self.stamps)
        moving = np.flatnonzero(steps > rest_speed)
        keep = slice(moving[0], moving[-1] + 2) if moving.size else slice(0, 1)
        return replace(self, stamps=self.stamps[keep], values=self.values[keep],
                       contributions=None if self.contributions is None else self.contributions[keep])


class MovementRecorder:
    """Collects the samples of the movement under way (a few array appends per sample, no computation)."""

    def __init__(self):
        self._stamps, self._values, self._contributions = [], [], []
        self.dropped = 0
        self.active = False

    def start(self) -> None:
        self._stamps, self._values, self._contributions = [], [], []
        self.dropped = 0
        self.active = True

    def add(self, stamp: float, values, contributions=None) -> None:
        if self.active:
            self._stamps.append(float(stamp))
            self._values.append(np.array(values, dtype=float).reshape(-1))
            self._contributions.append(None if contributions is None else np.array(contributions, dtype=float))

    def drop(self) -> None:
        if self.active:
            self.dropped += 1

    def finish(self, ended: str) -> Movement | None:
        """The movement, or None when none was under way or it has no sample; recording stops."""
        if not self.active:
            return None
        self.active = False
        if not self._stamps:
            return None
        contributions = (np.stack(self._contributions) if all(c is not None for c in self._contributions)
                         else None)
        return Movement(np.array(self._stamps), np.stack(self._values), contributions, self.dropped, ended)


# ------------------------------------------------------------------ decision
@dataclass(frozen=True)
class Decision:
    """What to do with one movement, and the evidence it rests on.

    Attributes
    ----------
    verdict : Verdict
    primitive : str or None
        The primitive it merged into, or the name it is added under; None when ignored.
    reason : str
        For ``ignored``, an :class:`IgnoredBecause`; else ``""``.
    evidence : dict
        ``n_samples``, ``duration`` (s), ``duration_fraction`` (of the library's mean duration),
        ``dropped``, ``dropped_fraction``, ``residual`` (fraction of the range), ``nearest`` (the
        primitive of least novelty), ``novelty`` ({primitive: {"n_d": fraction of the range,
        "n_m": Mahalanobis, "n_d_shape": n_d / sqrt(1 + 1/n_demos)}}), ``distinct_ratio`` (the nearest's
        n_d_shape over the second nearest's, when it was needed), ``contributions``
        ({primitive: mean d_n over the movement}, when recorded), ``ended``.
    applied : bool
        The library was changed accordingly.
    """

    verdict: Verdict
    primitive: str | None
    reason: str
    evidence: dict = field(default_factory=dict)
    applied: bool = False

    def to_json(self) -> dict:
        return {"verdict": str(self.verdict), "primitive": self.primitive, "reason": str(self.reason),
                "applied": self.applied, **self.evidence}


def _range_norm(library: ProMPLibrary) -> float:
    return float(np.linalg.norm(library.data_scale()))


def new_primitive_name(library: ProMPLibrary) -> str:
    """The first ``learned_<k>`` (k = 1, 2, ...) the library does not have."""
    k = 1
    while f"{LEARNED_PREFIX}{k}" in library.names:
        k += 1
    return f"{LEARNED_PREFIX}{k}"


def decide(library: ProMPLibrary, movement: Movement, parameters: dict | None = None) -> Decision:
    """The decision about a finished movement (see the module's description); the library is not changed."""
    parameters = learning_parameters(parameters)
    n_samples = len(movement.stamps)
    scale = _range_norm(library)
    evidence = {"n_samples": n_samples, "duration": movement.duration,
                "duration_fraction": movement.duration / library.duration, "dropped": movement.dropped,
                "dropped_fraction": movement.dropped / max(n_samples + movement.dropped, 1),
                "ended": movement.ended}

    def ignored(reason: IgnoredBecause) -> Decision:
        return Decision(Verdict.IGNORED, None, str(reason), evidence)

    if (n_samples < library.basis.n_basis or movement.duration <= 0
            or evidence["duration_fraction"] < parameters["learning_min_duration"]):
        return ignored(IgnoredBecause.TOO_SHORT)
    if evidence["dropped_fraction"] > parameters["learning_max_dropped"]:
        return ignored(IgnoredBecause.DROPPED_SAMPLES)
    phase = demo_phase(n_samples, movement.stamps)
    weights = fit_weights(library.basis, phase, movement.values)
    residual = movement.values - library.basis(phase) @ weights.T
    evidence["residual"] = float(np.sqrt(np.mean(np.sum(residual ** 2, axis=1)))) / scale
    if movement.contributions is not None and movement.contributions.shape[1] == len(library):
        evidence["contributions"] = dict(zip(library.names, movement.contributions.mean(axis=0).tolist()))
    observation_variance = (NOVELTY_OBSERVATION_NOISE * library.data_scale()) ** 2
    measures = {p.name: novelty(p, library.basis, phase, movement.values, observation_variance)
                for p in library.primitives}
    evidence["novelty"] = {name: {"n_d": m["n_d"][0] / scale, "n_m": m["n_m"][0]} for name, m in measures.items()}
    for p in library.primitives:
        evidence["novelty"][p.name]["n_d_shape"] = evidence["novelty"][p.name]["n_d"] / np.sqrt(1.0 + 1.0 / p.n_demos)
    ranked = sorted(evidence["novelty"], key=lambda name: evidence["novelty"][name]["n_d_shape"])
    nearest = ranked[0]
    evidence["nearest"] = nearest
    if evidence["residual"] > parameters["learning_max_residual"]:
        return ignored(IgnoredBecause.TOO_NOISY)
    distance = evidence["novelty"][nearest]["n_d_shape"]
    if distance <= parameters["learning_merge_distance"]:
        return Decision(Verdict.MERGED, nearest, "", evidence)
    if len(ranked) > 1:
        evidence["distinct_ratio"] = distance / evidence["novelty"][ranked[1]]["n_d_shape"]
        if (distance < DISTINCT_MATCH_REACH * parameters["learning_add_distance"]
                and evidence["distinct_ratio"] <= parameters["learning_distinct_ratio"]):
            return Decision(Verdict.MERGED, nearest, "", evidence)
    if distance < parameters["learning_add_distance"]:
        return ignored(IgnoredBecause.AMBIGUOUS)
    if len(library) >= parameters["max_primitives"]:
        return ignored(IgnoredBecause.LIBRARY_FULL)
    return Decision(Verdict.ADDED, new_primitive_name(library), "", evidence)


def apply_decision(library: ProMPLibrary, decision: Decision, movement: Movement) -> ProMPLibrary:
    """The library grown by a decision (``added`` or ``merged``); ``ignored`` leaves it as it is."""
    if decision.verdict == Verdict.IGNORED:
        return library
    return library.add_demonstration(decision.primitive, movement.values, movement.stamps)


class Learner:
    """The library as movements teach it: decides at each end of a movement and, in ``auto``, applies.

    Parameters
    ----------
    library : ProMPLibrary
    mode : LearningMode or str
    parameters : dict, optional
        Learning parameters (:data:`LEARNING_PARAMETERS`) over their defaults.
    rest_speed : float, optional
        Rest at either end of a movement, slower than this (units/s), is left out of it.

    Attributes
    ----------
    library : ProMPLibrary
        The current library (a new object after every change).
    counts : dict
        Decisions per verdict, and ``applied``.
    last : tuple of (Decision, Movement) or None
    """

    def __init__(self, library: ProMPLibrary, mode: LearningMode | str = LearningMode.SUGGEST,
                 parameters: dict | None = None, rest_speed: float | None = None):
        self.library = library
        self.mode = learning_mode(mode)
        self.parameters = learning_parameters(parameters)
        self.rest_speed = rest_speed
        self.counts = {**{str(v): 0 for v in Verdict}, "applied": 0}
        self.last = None

    def configure(self, mode=None, **parameters) -> None:
        """Change the mode and parameters; all are checked first, none changes if one is invalid."""
        new_mode = self.mode if mode is None else learning_mode(mode)
        self.parameters = learning_parameters(parameters, self.parameters)
        self.mode = new_mode

    def end_of_movement(self, movement: Movement | None) -> Decision | None:
        """Decide about a finished movement and, in mode ``auto``, apply it; None in mode ``off`` or without
        a movement."""
        if self.mode == LearningMode.OFF or movement is None:
            return None
        movement = movement.trimmed(self.rest_speed)
        decision = decide(self.library, movement, self.parameters)
        self.counts[str(decision.verdict)] += 1
        self.last = (decision, movement)
        if self.mode == LearningMode.AUTO and decision.verdict != Verdict.IGNORED:
            decision = self._apply(decision, movement)
        return decision

    def learn_last(self) -> Decision:
        """Apply the last movement's decision (an ``ignored`` one: add the movement as a new primitive).

        Raises
        ------
        ValueError
            When no movement was decided yet, it was applied already, or the library is at the file limit.
        """
        if self.last is None:
            raise ValueError("no movement has ended yet")
        decision, movement = self.last
        if decision.applied:
            raise ValueError(f"the last movement was {decision.verdict} already ({decision.primitive})")
        if decision.verdict == Verdict.IGNORED:
            decision = replace(decision, verdict=Verdict.ADDED, primitive=new_primitive_name(self.library))
        return self._apply(decision, movement)

    def _apply(self, decision: Decision, movement: Movement) -> Decision:
        self.library = apply_decision(self.library, decision, movement)
        decision = replace(decision, applied=True)
        self.counts["applied"] += 1
        self.last = (decision, movement)
        return decision
