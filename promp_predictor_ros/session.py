"""Everything the predictor node does that is not ROS: one movement after another.

A :class:`PredictionSession` turns a stream of stamped samples into core
predictions. It decides when a movement starts and ends, feeds the core's live
timing layer (:mod:`promp_predictor_ros.core.timing`) with the time since the
movement's start, drops bad samples with a reason, limits the publish rate and
applies live parameter changes. The ROS node (:mod:`promp_predictor_ros.node`) and the
offline bag replay both feed their messages through :meth:`PredictionSession.step_message`,
so for the same samples they produce the same predictions.

Nothing here imports rclpy: messages are read by attribute (``msg.header.stamp.sec``,
``msg.name``, ``msg.position``, ``msg.point.x``), which rclpy messages and the
messages decoded from a bag by mcap-ros2-support or rosbags all have.
"""

from __future__ import annotations

import math
import operator
from collections import Counter
from dataclasses import dataclass
from enum import StrEnum
from time import monotonic

import numpy as np

from .core import METHODS, PARAMETERS, LibraryFormatError, Method, ParameterSpec, ProMPLibrary
from .core.parameters import TOOL_DEFAULTS
from .core.predictors import Prediction
from .core.timing import (
    TIMING_NAMES,
    TIMING_PARAMETERS,
    TimedPrediction,
    make_timed_predictor,
    validate_timing_parameters,
)
from .node_interface import InputType


class StartMode(StrEnum):
    """When a movement starts (the ``start_mode`` parameter; :data:`CHOICES` says what each value does)."""

    SERVICE = "service"
    FIRST_SAMPLE = "first_sample"
    MOTION = "motion"


class EndReason(StrEnum):
    """Why a movement ended."""

    OVERRUN = "overrun"              # its phase passed 1 + overrun
    REST = "rest"                    # rest_time below start_speed, in start mode 'motion'
    PREDICTOR_ERROR = "predictor_error"  # the predictor failed on a sample: its state cannot be trusted
    CLOCK_JUMP = "clock_jump"        # the stamps moved to another timeline (see STAMP_RESYNC_SAMPLES)


class Status(StrEnum):
    """What became of a sample (:attr:`Outcome.status`)."""

    PUBLISHED = "published"          # processed; publish its prediction
    PROCESSED = "processed"          # processed; not published because of publish_rate
    IDLE = "idle"                    # no movement under way
    DROPPED = "dropped"              # not usable (see DropReason)


class DropReason(StrEnum):
    """Why a sample was dropped (:data:`DROP_REASONS` says what each means)."""

    NON_FINITE = "non_finite"
    MISSING_JOINT = "missing_joint"
    DUPLICATE_JOINT = "duplicate_joint"
    LENGTH_MISMATCH = "length_mismatch"
    DOF_MISMATCH = "dof_mismatch"
    INVALID_STAMP = "invalid_stamp"
    STAMP_NOT_INCREASING = "stamp_not_increasing"
    STAMP_JUMP = "stamp_jump"
    OUT_OF_RANGE = "out_of_range"
    PREDICTOR_ERROR = "predictor_error"


#: Parameters with a fixed set of values: each value (an Enum member) and what it means.
CHOICES = {
    "method": {
        Method.LIBRARY: "the paper's library method (Oikonomou et al. 2024)",
        Method.BASELINE: "classify and condition (Dermy et al. 2017)",
    },
    "start_mode": {
        StartMode.SERVICE: "a movement starts at the first sample after start-up or after ~/reset; "
                           "once it ends, samples are ignored until the next ~/reset",
        StartMode.FIRST_SAMPLE: "as 'service', but after a movement ends the next sample starts a new one",
        StartMode.MOTION: "a movement starts when the speed exceeds start_speed after a rest and ends after "
                          "rest_time below start_speed; its first sample is where the speed began to rise "
                          "(start_backdate) or the last sample below start_speed",
    },
}

#: The most samples before a movement's detected start that ``start_backdate`` looks back over.
START_LOOKBACK = 1000

#: Numeric parameters of the session (the predictor's own are in ``core.PARAMETERS``, the timing layer's,
#: ``duration`` among them, in ``core.timing.TIMING_PARAMETERS``).
SESSION_PARAMETERS = (
    ParameterSpec("start_speed", 0.05, 0.0, 1e6,
                  "speed (Euclidean norm over the DoFs, input units per second) above which a movement "
                  "starts, and below which the body rests, in start_mode 'motion'", low_open=True),
    ParameterSpec("rest_time", 0.5, 0.0, 3600.0,
                  "seconds below start_speed that end a movement in start_mode 'motion'", low_open=True),
    ParameterSpec("start_backdate", True, 0, 1,
                  "in start_mode 'motion', start a movement where the speed began to rise (the latest sample "
                  f"from which it rose step after step to above start_speed, at most {START_LOOKBACK} samples "
                  "back) instead of at the last sample below start_speed", boolean=True),
    ParameterSpec("overrun", 0.2, 0.0, 10.0,
                  "a movement ends when its time passes (1 + overrun) x its duration (the fixed one or the "
                  "estimate)"),
    ParameterSpec("publish_rate", 0.0, 0.0, 100000.0,
                  "most predictions published per second of stamp time; 0 publishes after every sample"),
    ParameterSpec("display_rate", 10.0, 0.0, 100000.0,
                  "most trajectory, path and marker messages per second of stamp time (they cost far more "
                  "to build than the arrays); 0 sends them with every published prediction"),
    ParameterSpec("band_sigma", 2.0, 0.0, 100.0,
                  "half-width of the lower/upper band in standard deviations"),
    ParameterSpec("max_stamp_jump", 10.0, 0.0, 1e9,
                  "a sample stamped more than this many seconds after the previous one is dropped "
                  "(stamp_jump)", low_open=True),
)

#: Every numeric parameter a session accepts: its own, the timing layer's and both predictors' (shared ones once).
NUMERIC_PARAMETERS = {spec.name: spec for spec in (*SESSION_PARAMETERS, *TIMING_PARAMETERS)}
for _method in METHODS:
    NUMERIC_PARAMETERS.update({spec.name: spec for spec in PARAMETERS[_method]})

#: The session's default of each numeric parameter: the spec's, but the tools' where they differ (the node
#: calibrates its bands by default; the core's default is the method as published).
NUMERIC_DEFAULTS = {name: TOOL_DEFAULTS.get(name, spec.default) for name, spec in NUMERIC_PARAMETERS.items()}

#: Parameters whose change rebuilds the predictor and feeds it the movement under way again.
REBUILD_PARAMETERS = ("method", "calibration", *TIMING_NAMES)

#: Most seconds a parameter change may spend feeding the rebuilt predictor the movement under way; the samples
#: wait meanwhile (the node's input queue holds 1 s at 1 kHz). The baseline's update grows with the samples
#: conditioned on: 400 samples took 4.8 s.
REBUILD_SECONDS = 1.0

#: Samples in a row whose stamps follow each other but not the stream before them (each dropped as
#: stamp_not_increasing or stamp_jump) after which the session takes the stream to run on a new clock: it
#: resets, as ~/reset does, and takes the last of them as the first sample after the reset.
STAMP_RESYNC_SAMPLES = 5

#: Why a sample can be dropped.
DROP_REASONS = {
    DropReason.NON_FINITE: "a value or the stamp is NaN or Inf",
    DropReason.MISSING_JOINT: "a joint to predict (joint_names, or the library's DoF names) is not in the "
                              "JointState",
    DropReason.DUPLICATE_JOINT: "the JointState names a joint more than once",
    DropReason.LENGTH_MISMATCH: "the JointState's names and positions differ in length",
    DropReason.DOF_MISMATCH: "the sample has a different number of values than the library has DoFs",
    DropReason.INVALID_STAMP: "the stamp's nanosec is not below 10^9",
    DropReason.STAMP_NOT_INCREASING: "the stamp is not later than the previous sample's",
    DropReason.STAMP_JUMP: "the stamp is more than max_stamp_jump seconds after the previous sample's",
    DropReason.OUT_OF_RANGE: "the predictor refused the sample (ValueError), which changed nothing",
    DropReason.PREDICTOR_ERROR: "the predictor failed on the sample or gave a non-finite prediction; "
                                "the movement under way ends, as after ~/reset",
}

#: Tolerance of the publish-rate test, in seconds of stamp time.
_RATE_TOLERANCE = 1e-9


class SampleError(ValueError):
    """A sample that cannot be used, and why (``reason``)."""

    def __init__(self, reason: DropReason, detail: str):
        super().__init__(detail)
        self.reason = reason
        self.detail = detail


def stamp_seconds(stamp) -> float:
    """A ``builtin_interfaces/Time`` (``sec``, ``nanosec``) as float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def message_stamp(stamp) -> float:
    """A message's ``builtin_interfaces/Time`` as float seconds; SampleError ``invalid_stamp`` if its
    ``nanosec`` is not in [0, 10^9)."""
    if not 0 <= stamp.nanosec < 1_000_000_000:
        raise SampleError(DropReason.INVALID_STAMP, f"stamp {stamp.sec} s {stamp.nanosec} ns: nanosec must be "
                                                    "below 10^9")
    return stamp.sec + stamp.nanosec * 1e-9


def joint_positions(names, positions, joint_names=()) -> np.ndarray:
    """The positions of ``joint_names``, in that order, from a JointState's ``name`` and ``position``.

    Parameters
    ----------
    names : sequence of str
    positions : sequence of float
    joint_names : sequence of str
        Joints to pick, in this order; empty picks all, in message order.

    Raises
    ------
    SampleError
        ``length_mismatch``, ``duplicate_joint`` (the message names a joint
        more than once) or ``missing_joint``.
    """
    if len(names) != len(positions):
        raise SampleError(DropReason.LENGTH_MISMATCH, f"JointState has {len(names)} names and "
                                                      f"{len(positions)} positions")
    index = {name: i for i, name in enumerate(names)}
    if len(index) != len(names):
        repeated = sorted(name for name, count in Counter(names).items() if count > 1)
        raise SampleError(DropReason.DUPLICATE_JOINT, f"JointState names more than once: {_listed(repeated)}")
    values = np.asarray(positions, dtype=float)
    if not joint_names:
        return values
    missing = [name for name in joint_names if name not in index]
    if missing:
        raise SampleError(DropReason.MISSING_JOINT, f"JointState lacks joint(s) {_listed(missing)} "
                                                    f"(has {_listed(names) or 'none'})")
    return values[[index[name] for name in joint_names]]


#: The most names a drop's account lists (a JointState may name thousands).
LISTED_NAMES = 10


def _listed(names) -> str:
    """The first :data:`LISTED_NAMES` of ``names``, comma-separated, and how many more there are."""
    more = len(names) - LISTED_NAMES
    return ", ".join(names[:LISTED_NAMES]) + (f" and {more} more" if more > 0 else "")


def named_dofs(library: ProMPLibrary) -> tuple:
    """The library's DoF names, or () when its DoFs have none (the names ``dof0``, ``dof1``, ... that
    ``ProMPLibrary.train`` gives DoFs without names)."""
    unnamed = tuple(f"dof{i}" for i in range(library.n_dofs))
    return () if library.dof_names == unnamed else library.dof_names


def check_point_axes(axes: str) -> str:
    """Return ``axes`` if it is a non-empty string of distinct letters of ``xyz``, else ValueError."""
    if (not isinstance(axes, str) or not axes or any(a not in "xyz" for a in axes)
            or len(set(axes)) != len(axes)):
        raise ValueError(f"point_axes must be distinct letters of 'xyz' such as 'xy', got {axes!r}")
    return axes


def check_joint_names(names) -> tuple:
    """``names`` as a tuple if it is a sequence of distinct strings (empty: every joint), else ValueError."""
    if (isinstance(names, str) or not isinstance(names, (list, tuple))
            or not all(isinstance(name, str) for name in names)):
        raise ValueError(f"joint_names must be a list of joint names, got {names!r}")
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(f"joint_names lists {', '.join(repeated)} more than once")
    return tuple(names)


def point_coordinates(point, axes: str) -> np.ndarray:
    """The coordinates ``axes`` (e.g. ``'xy'``) of a ``geometry_msgs/Point``-like object."""
    return np.array([getattr(point, axis) for axis in axes], dtype=float)


@dataclass(frozen=True)
class Outcome:
    """What became of one sample.

    Attributes
    ----------
    status : Status
        Published, processed (not published because of ``publish_rate``),
        idle (no movement under way) or dropped.
    prediction : TimedPrediction or None
        The core's prediction after this sample (processed or published), in time.
    phase : float or None
        The phase the predictor gave the sample.
    reason : DropReason or None
        Why a dropped sample was dropped.
    detail : str
        A readable account of a dropped sample.
    display : bool
        Also send the trajectory, path and markers of this prediction
        (published, and ``display_rate`` allows it).
    started : bool
        This sample started a movement.
    ended : EndReason or None
        Why a movement ended at this sample; the sample itself is then not
        part of it.
    stamp, values : float and ndarray (D,), or None
        The sample the predictor was fed (processed or published).
    """

    status: Status
    prediction: TimedPrediction | None = None
    phase: float | None = None
    reason: DropReason | None = None
    detail: str = ""
    display: bool = False
    started: bool = False
    ended: EndReason | None = None
    stamp: float | None = None
    values: np.ndarray | None = None

    @property
    def publish(self) -> bool:
        return self.status == Status.PUBLISHED


class _History:
    """The current movement's samples, kept to rebuild the predictor when a parameter of REBUILD_PARAMETERS changes."""

    def __init__(self, n_dofs: int):
        self.stamps = np.empty(256)
        self.values = np.empty((256, n_dofs))
        self.size = 0

    def append(self, stamp: float, values: np.ndarray) -> None:
        if self.size == len(self.stamps):
            self.stamps = np.concatenate([self.stamps, np.empty(self.size)])
            self.values = np.concatenate([self.values, np.empty_like(self.values)])
        self.stamps[self.size], self.values[self.size] = stamp, values
        self.size += 1

    def clear(self) -> None:
        self.size = 0


class _RecentSamples:
    """The last START_LOOKBACK samples taken outside a movement, with the speed of the step into each (a ring)."""

    def __init__(self, n_dofs: int):
        self.stamps = np.empty(START_LOOKBACK)
        self.values = np.empty((START_LOOKBACK, n_dofs))
        self.speeds = np.empty(START_LOOKBACK)
        self.clear()

    def append(self, stamp: float, values: np.ndarray, speed: float | None) -> None:
        slot = self._next
        self.stamps[slot], self.values[slot] = stamp, values
        self.speeds[slot] = math.nan if speed is None else speed
        self._next = (slot + 1) % START_LOOKBACK
        self.size = min(self.size + 1, START_LOOKBACK)

    def clear(self) -> None:
        self.size = 0
        self._next = 0

    def rise_start(self, stamp: float) -> int:
        """How many samples before the last one the speed began to rise to the step after it (0: at the last).

        The last sample must be the one at ``stamp`` (else 0). Going back from it, the start moves one sample
        earlier while the step into the sample is faster than the step into the one before it (both known):
        the speed rose step after step from there.
        """
        if self.size == 0 or self.stamps[self._next - 1] != stamp:
            return 0
        order = (self._next - 1 - np.arange(self.size)) % START_LOOKBACK            # newest first
        speeds = self.speeds[order]
        back = 0
        while back + 1 < self.size and speeds[back + 1] < speeds[back]:             # NaN compares False
            back += 1
        return back

    def last(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        """Stamps (count,) and values (count, D) of the last ``count`` samples, oldest first."""
        order = (self._next - count + np.arange(count)) % START_LOOKBACK
        return self.stamps[order], self.values[order]


@dataclass(frozen=True)
class PreparedLibrary:
    """A library loaded and checked for a session, with a predictor built for it.

    Made by :meth:`PredictionSession.prepare_library`, used by :meth:`PredictionSession.use_library`.
    """

    path: str
    library: ProMPLibrary
    predictor: object
    #: The method and predictor and timing parameters the predictor was built with.
    method: Method
    parameters: dict


class PredictionSession:
    """Movements, phase, bad samples and live parameters around one core predictor.

    Parameters
    ----------
    library : ProMPLibrary
    input_type : InputType
        What :meth:`step_message` reads.
    joint_names : sequence of str
        For ``joint_state``: distinct joints to pick, in this order; one per
        library DoF. Empty takes the library's DoF names (extra joints of a
        message, such as a gripper's, are left out), or, for a library whose
        DoFs have no names (:func:`named_dofs`), every joint of a message in
        message order. A message that lacks a joint to pick is dropped
        (``missing_joint``), one that names a joint twice too (``duplicate_joint``).
    point_axes : str
        For ``point``: the coordinates to pick, e.g. ``'xy'``; one per library DoF.
    **parameters
        ``method``, ``start_mode``, any of :data:`SESSION_PARAMETERS`, any
        timing parameter (``core.timing.TIMING_PARAMETERS``) and any
        predictor parameter of either method (``core.PARAMETERS``); the rest
        take their defaults. Predictor parameters of the other method are kept
        for when ``method`` switches.

    Raises
    ------
    ValueError
        A parameter or the input selection is invalid, or a predictor built
        from ``library`` fails on the library's own start (one trial update).

    Notes
    -----
    The predictor is the core's timing layer over the method
    (:func:`~promp_predictor_ros.core.timing.make_timed_predictor`, calibrated
    when ``calibration`` is on), fed ``observe(stamp - start, values)`` with
    ``start`` the stamp of the movement's first sample: with ``duration`` 0 it
    estimates the movement's duration online, a positive ``duration`` fixes it
    (phase ``(stamp - start) / duration``). A movement ends at the first sample
    whose ``(stamp - start) / duration`` exceeds ``1 + overrun``, ``duration``
    the fixed one or the estimate after the sample before (and, in start mode
    ``motion``, after ``rest_time`` at rest); that sample is not part of it.
    Speed is the norm of the difference of consecutive samples over their
    stamp difference. In start mode ``motion`` a movement is detected when the
    speed passes ``start_speed``, after it began: with ``start_backdate`` its
    first sample is where the speed began to rise, found among the last
    :data:`START_LOOKBACK` samples, and every sample from there is fed.

    The publish- and display-rate limits count stamp time, not wall time, so
    that a replay at any speed publishes the same predictions; the first
    prediction of a movement is always published and displayed. Every processed sample updates the
    predictor, published or not.

    A dropped sample changes nothing (it is counted), but for two: a
    ``predictor_error`` ends the movement under way, as :meth:`reset` does; and
    the :data:`STAMP_RESYNC_SAMPLES`-th sample in a row whose stamps follow each
    other but not the stream before them resets the session and is taken as the
    first sample after the reset (the stream runs on a new clock: a restarted
    publisher or a clock jump). A sample that ends a movement by its stamp
    (``overrun``) ends it also when the predictor then refuses it.
    """

    def __init__(self, library: ProMPLibrary, input_type: InputType | str = InputType.JOINT_STATE, joint_names=(),
                 point_axes: str = "xy", **parameters):
        if input_type not in tuple(InputType):
            raise ValueError(f"input_type must be one of {', '.join(InputType)}, got {input_type!r}")
        self.input_type = InputType(input_type)
        self.joint_names = check_joint_names(joint_names)
        self.point_axes = check_point_axes(point_axes) if self.input_type == InputType.POINT else point_axes
        self._check_input_fits(library)
        self._set_library(library)
        self.parameters = {"method": Method.LIBRARY, "start_mode": StartMode.SERVICE}
        self.parameters.update(NUMERIC_DEFAULTS)
        self.counts = {"received": 0, "processed": 0, "published": 0, "idle": 0, "movements": 0}
        self.drops = dict.fromkeys(DROP_REASONS, 0)
        self._predictor = None
        self.movement_start = None
        self._last_prediction = None
        self.configure(**parameters)
        _try_predictor(self._predictor, library)
        self.reset()

    # ------------------------------------------------------------------ queries
    @property
    def method(self) -> Method:
        return self.parameters["method"]

    @property
    def predictor(self):
        """The core predictor in use: a TimedPredictor over the method (calibrated when ``calibration`` is on)."""
        return self._predictor

    @property
    def duration(self) -> float:
        """Seconds that span phase 0 to 1: the fixed ``duration``, else the movement's estimate after its last
        sample (the library's mean duration before its first)."""
        return self._duration

    @property
    def last_prediction(self) -> TimedPrediction | None:
        """The prediction after the movement's last sample; None outside a movement."""
        return self._last_prediction if self.in_movement else None

    @property
    def data_scale(self) -> float:
        """The largest per-DoF range of the library (sizes lines and lanes of the markers)."""
        return self._data_scale

    @property
    def in_movement(self) -> bool:
        return self.movement_start is not None

    @property
    def selected_joints(self) -> tuple:
        """The joints a JointState must have, in the order they are predicted; () takes every joint in
        message order (no ``joint_names``, a library without DoF names)."""
        return self._joints

    def band(self, prediction: Prediction) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper band, mean -/+ ``band_sigma`` standard deviations, each (T, D)."""
        half_width = self.parameters["band_sigma"] * np.sqrt(prediction.variance)
        return prediction.mean - half_width, prediction.mean + half_width

    def predictor_parameters(self, method: Method | str | None = None) -> dict:
        """The current values of the predictor parameters of ``method`` (default: the method in use) and of the
        timing parameters."""
        names = (*(spec.name for spec in PARAMETERS[method or self.method]), *TIMING_NAMES)
        return {name: self.parameters[name] for name in names}

    # ------------------------------------------------------------ configuration
    def configure(self, **changes) -> None:
        """Change parameters live; every value is checked first and none changes if one is invalid.

        A change of ``method``, ``calibration`` or a timing parameter (:data:`REBUILD_PARAMETERS`)
        rebuilds the predictor and feeds it the current movement's samples again, so the movement goes on.

        Raises
        ------
        ValueError
            Naming the parameter and its range or choices, or the core's reason;
            also when the rebuilt predictor fails on the movement's samples.
        """
        merged = dict(self.parameters)
        for name, value in changes.items():
            if name in CHOICES:
                choices = tuple(CHOICES[name])
                if value not in choices:
                    raise ValueError(f"parameter '{name}' must be one of {', '.join(choices)}, got {value!r}")
                merged[name] = choices[choices.index(value)]
            elif name in NUMERIC_PARAMETERS:
                merged[name] = NUMERIC_PARAMETERS[name].validate(value)
            else:
                raise ValueError(f"unknown parameter '{name}' (known: "
                                 f"{', '.join(sorted([*CHOICES, *NUMERIC_PARAMETERS]))})")
        validate_timing_parameters({name: merged[name] for name in TIMING_NAMES})     # their ranges together
        method = merged["method"]
        core_values = {spec.name: merged[spec.name] for spec in PARAMETERS[method]}
        rebuild = self._predictor is None or any(merged[name] != self.parameters[name] for name in REBUILD_PARAMETERS)
        if rebuild:
            predictor = build_predictor(method, self.library, {**core_values,
                                                               **{name: merged[name] for name in TIMING_NAMES}})
            replayed = None if self._predictor is None else self._replay_history(predictor)
            self._predictor = predictor
        else:
            self._predictor.configure(**core_values)
        self.parameters = merged
        if rebuild:
            self._duration = self._prior_duration() if replayed is None else replayed
        if not self.in_movement and merged["start_mode"] == StartMode.FIRST_SAMPLE:
            self._armed = True

    def prepare_library(self, path) -> PreparedLibrary:
        """Load the library at ``path`` and build a predictor for it with the parameters in use.

        Changes nothing in the session: it may run while another thread feeds
        samples (it only reads the parameters); :meth:`use_library` swaps the
        result in. The predictor is tried once on the library's own start.

        Raises
        ------
        LibraryFormatError
            Naming the file and what is wrong with it, or why it does not fit
            the input (DoF count) or the predictor (cannot be built, or fails).
        """
        library = ProMPLibrary.load(path)
        method, parameters = self.method, self.predictor_parameters()
        try:
            self._check_input_fits(library)
            predictor = build_predictor(method, library, parameters)
            _try_predictor(predictor, library)
        except (ValueError, ArithmeticError) as error:
            raise LibraryFormatError(f"{path}: {error}") from None
        return PreparedLibrary(str(path), library, predictor, method, parameters)

    def use_library(self, prepared: PreparedLibrary) -> ProMPLibrary:
        """Use a prepared library from the next sample on, starting over (the movement ends, as with :meth:`reset`).

        If the method or its parameters changed since it was prepared, its
        predictor is built again with the current ones.

        Raises
        ------
        LibraryFormatError
            When that predictor cannot be built; the old library stays.
        """
        predictor = prepared.predictor
        if (prepared.method, prepared.parameters) != (self.method, self.predictor_parameters()):
            try:
                predictor = build_predictor(self.method, prepared.library, self.predictor_parameters())
            except (ValueError, ArithmeticError) as error:
                raise LibraryFormatError(f"{prepared.path}: {error}") from None
        self._set_library(prepared.library)
        self._predictor = predictor
        self.reset()
        return prepared.library

    def _set_library(self, library: ProMPLibrary) -> None:
        self.library = library
        self._data_scale = float(library.data_scale().max())
        self._library_duration = library.duration      # a mean over the primitives: not once per sample
        self._history = _History(library.n_dofs)
        self._recent = _RecentSamples(library.n_dofs)
        self._joints = self.joint_names or named_dofs(library)

    def _check_input_fits(self, library: ProMPLibrary) -> None:
        selected = self.joint_names if self.input_type == InputType.JOINT_STATE else self.point_axes
        if selected and len(selected) != library.n_dofs:
            what = "joint_names" if self.input_type == InputType.JOINT_STATE else "point_axes"
            raise ValueError(f"{what} selects {len(selected)} values ({', '.join(selected)}), the library has "
                             f"{library.n_dofs} DoFs ({', '.join(library.dof_names)})")

    def _prior_duration(self) -> float:
        """The duration before a movement's first sample: the fixed one, else the library's mean."""
        return self.parameters["duration"] or self._library_duration

    def _replay_history(self, predictor) -> float | None:
        """Feed the movement under way to ``predictor``; its duration after the last sample (None: no sample)."""
        history = self._history
        if not self.in_movement or history.size == 0:
            return None
        times = history.stamps[:history.size] - self.movement_start
        deadline = monotonic() + REBUILD_SECONDS
        for k, (stamp, values) in enumerate(zip(times, history.values[:history.size])):
            try:
                prediction = predictor.observe(stamp, values)
            except Exception as error:                 # the new predictor's: the change is refused
                raise ValueError(f"the rebuilt predictor failed on sample {k + 1} of the movement under way "
                                 f"({type(error).__name__}: {error}); change it after ~/reset") from None
            if monotonic() > deadline:
                raise ValueError(f"the rebuilt predictor took more than {REBUILD_SECONDS:g} s to catch up with the "
                                 f"movement under way ({k + 1} of its {history.size} samples fed); change it after "
                                 "~/reset")
        return 1.0 / prediction.phase_rate

    # ---------------------------------------------------------------- movements
    def reset(self) -> None:
        """End the movement under way and forget the last sample; the next movement starts afresh.

        In start modes ``service`` and ``first_sample`` the next sample starts
        it; in ``motion`` the next motion after a rest does. Counters are kept.
        In ``motion`` the samples from the movement's first (see ``start_backdate``)
        to the last rest sample are fed before the sample that started it (they
        were counted ``idle`` when they arrived).
        """
        self._end_movement()
        self._armed = True
        self._last_stamp = None
        self._last_values = None
        self._last_speed = None
        self._off_clock_run = None
        self._recent.clear()

    def _start_movement(self, stamp: float) -> None:
        self._predictor.reset()
        self._history.clear()
        self._recent.clear()
        self.movement_start = stamp
        self._duration = self._prior_duration()
        self._last_publish = None
        self._last_display = None
        self._last_moving = stamp
        self.counts["movements"] += 1

    def _end_movement(self) -> None:
        self.movement_start = None
        self._duration = self._prior_duration()
        self._armed = self.parameters["start_mode"] == StartMode.FIRST_SAMPLE

    # ------------------------------------------------------------------ samples
    def extract(self, message) -> tuple[float, np.ndarray]:
        """Stamp (s) and values of a JointState or PointStamped message, as configured.

        Raises
        ------
        SampleError
        """
        stamp = message_stamp(message.header.stamp)
        if self.input_type == InputType.JOINT_STATE:
            return stamp, joint_positions(message.name, message.position, self._joints)
        return stamp, point_coordinates(message.point, self.point_axes)

    def step_message(self, message) -> Outcome:
        """Feed one JointState or PointStamped message (see :meth:`extract` and :meth:`step`)."""
        try:
            stamp, values = self.extract(message)
        except SampleError as error:
            return self.reject(error)
        return self.step(stamp, values)

    def reject(self, error: SampleError) -> Outcome:
        """Count a sample that could not be read from its message as received and dropped."""
        self.counts["received"] += 1
        return self._drop(error.reason, error.detail)

    def _drop(self, reason: DropReason, detail: str, ended: EndReason | None = None) -> Outcome:
        self.drops[reason] += 1
        return Outcome(Status.DROPPED, reason=reason, detail=detail, ended=ended)

    def step(self, stamp: float, values) -> Outcome:
        """Feed one sample: ``values`` (D,) at ``stamp`` seconds.

        Returns
        -------
        Outcome
            Whether the sample was processed, published, ignored or dropped (and why).
        """
        self.counts["received"] += 1
        values = np.asarray(values, dtype=float).reshape(-1)
        if values.size != self.library.n_dofs:
            return self._drop(DropReason.DOF_MISMATCH,
                              f"sample has {values.size} values, the library has {self.library.n_dofs} DoFs "
                              f"({', '.join(self.library.dof_names)})")
        if not (math.isfinite(stamp) and np.isfinite(values).all()):
            return self._drop(DropReason.NON_FINITE,
                              f"sample at stamp {stamp!r} contains NaN or Inf: {values.tolist()}")
        ended = None
        if self._last_stamp is not None:
            off_clock = self._off_clock(stamp)
            if off_clock is None:
                self._off_clock_run = None
            elif self._count_off_clock(stamp) < STAMP_RESYNC_SAMPLES:
                return self._drop(*off_clock)
            else:                                      # the stream runs on a new clock
                ended = EndReason.CLOCK_JUMP if self.in_movement else None
                self.reset()
        previous_stamp, previous_values, previous_speed = self._last_stamp, self._last_values, self._last_speed
        speed = None if previous_stamp is None else _distance(values, previous_values) / (stamp - previous_stamp)

        motion = self.parameters["start_mode"] == StartMode.MOTION
        start_speed = self.parameters["start_speed"]
        last_moving = self._last_moving if self.in_movement else None
        if self.in_movement:
            if speed is not None and speed > start_speed:
                last_moving = stamp
            if (stamp - self.movement_start) / self._duration > 1.0 + self.parameters["overrun"]:
                ended = EndReason.OVERRUN
            elif motion and stamp - last_moving >= self.parameters["rest_time"]:
                ended = EndReason.REST
            if ended:
                self._end_movement()

        started = False
        before = (), ()                                # samples before this one that the movement starts with
        if not self.in_movement:
            if motion:
                rested = previous_speed is not None and previous_speed <= start_speed
                if not (rested and speed > start_speed):
                    return self._idle(stamp, values, speed, ended)
                before = self._motion_start(previous_stamp, previous_values)
                self._start_movement(before[0][0])
                self._last_moving = previous_stamp            # rest_time counts from the detection, back-dated or not
            elif self._armed:
                self._start_movement(stamp)
            else:
                return self._idle(stamp, values, speed, ended)
            started = True
            last_moving = self._last_moving

        try:
            for earlier_stamp, earlier_values in zip(*before):
                self._feed(earlier_stamp, earlier_values)
            phase, prediction = self._feed(stamp, values)
        except SampleError as error:
            return self._predictor_failed(error, started, ended)
        self._last_stamp, self._last_values, self._last_speed = stamp, values, speed
        self._last_moving = last_moving
        self.counts["processed"] += 1
        if _too_soon(stamp, self._last_publish, self.parameters["publish_rate"]):
            return Outcome(Status.PROCESSED, prediction, phase, started=started, ended=ended, stamp=stamp,
                           values=values)
        self._last_publish = stamp
        self.counts["published"] += 1
        display = not _too_soon(stamp, self._last_display, self.parameters["display_rate"])
        if display:
            self._last_display = stamp
        return Outcome(Status.PUBLISHED, prediction, phase, display=display, started=started, ended=ended,
                       stamp=stamp, values=values)

    def _off_clock(self, stamp: float) -> tuple[DropReason, str] | None:
        """Why a sample whose stamp does not follow the previous one (not later, or too far ahead) is dropped,
        and a readable account; None when it follows."""
        previous = self._last_stamp
        if stamp <= previous:
            return DropReason.STAMP_NOT_INCREASING, (
                f"stamp {stamp:.9f} s is not after the previous {previous:.9f} s (call ~/reset after a restart; "
                f"after {STAMP_RESYNC_SAMPLES} such samples in a row the session resets itself)")
        jump = self.parameters["max_stamp_jump"]
        if stamp - previous > jump:
            return DropReason.STAMP_JUMP, (f"stamp {stamp:.9f} s is {stamp - previous:.6g} s after the previous "
                                           f"{previous:.9f} s, more than max_stamp_jump {jump:g} s")
        return None

    def _count_off_clock(self, stamp: float) -> int:
        """How many samples in a row, up to this one, have not followed the stream but each other (each after
        the one before by at most max_stamp_jump)."""
        count, last = self._off_clock_run or (0, None)
        follows = last is not None and last < stamp <= last + self.parameters["max_stamp_jump"]
        count = count + 1 if follows else 1
        self._off_clock_run = (count, stamp)
        return count

    def _motion_start(self, rest_stamp: float, rest_values: np.ndarray) -> tuple:
        """Stamps and values of the samples a movement detected by motion starts with, up to the last rest sample
        (at ``rest_stamp``): from where the speed began to rise with ``start_backdate``, else that sample alone."""
        back = self._recent.rise_start(rest_stamp) if self.parameters["start_backdate"] else 0
        if back == 0:
            return (rest_stamp,), (rest_values,)
        return self._recent.last(back + 1)

    def _idle(self, stamp: float, values: np.ndarray, speed, ended: EndReason | None) -> Outcome:
        self._last_stamp, self._last_values, self._last_speed = stamp, values, speed
        self._recent.append(stamp, values, speed)
        self.counts["idle"] += 1
        return Outcome(Status.IDLE, ended=ended)

    def _predictor_failed(self, error: SampleError, started: bool, ended: EndReason | None) -> Outcome:
        """Drop a sample the predictor refused (nothing changes) or failed on (the movement ends)."""
        if started:                                    # the sample did not start a movement after all
            self.movement_start = None
            self.counts["movements"] -= 1
        if error.reason == DropReason.PREDICTOR_ERROR:
            ended = EndReason.PREDICTOR_ERROR if self.in_movement else ended
            self.reset()
        return self._drop(error.reason, error.detail, ended)

    def _feed(self, stamp: float, values: np.ndarray) -> tuple[float, TimedPrediction]:
        """Feed the predictor the sample at ``stamp - movement_start`` s; the phase it took and the prediction.

        SampleError ``out_of_range`` (it refused the sample, and changed nothing) or ``predictor_error`` (it
        failed, or its prediction is not finite)."""
        time = stamp - self.movement_start
        try:
            prediction = self._predictor.observe(time, values)
        except np.linalg.LinAlgError as error:         # a ValueError, but the predictor's failure
            raise SampleError(DropReason.PREDICTOR_ERROR, f"LinAlgError: {error}") from None
        except ValueError as error:
            raise SampleError(DropReason.OUT_OF_RANGE, str(error)) from None
        except Exception as error:                     # whatever the predictor raises: this sample's failure
            raise SampleError(DropReason.PREDICTOR_ERROR, f"{type(error).__name__}: {error}") from None
        if not _finite(prediction):
            raise SampleError(DropReason.PREDICTOR_ERROR, f"the prediction at {time:.6g} s into the movement is "
                                                          "not finite")
        self._history.append(stamp, values)
        self._duration = 1.0 / prediction.phase_rate
        self._last_prediction = prediction
        return prediction.observed_phase, prediction


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    """Euclidean distance of two samples; inf, without a warning, beyond the float range."""
    return math.hypot(*map(operator.sub, a.tolist(), b.tolist()))


def build_predictor(method: Method | str, library: ProMPLibrary, parameters: dict):
    """The predictor a session runs: the timing layer over ``method``, calibrated when ``calibration`` is on.

    ``parameters`` are the method's and the timing parameters (:meth:`PredictionSession.predictor_parameters`).
    """
    return make_timed_predictor(method, library, **parameters)


def _finite(prediction: TimedPrediction) -> bool:
    """Whether every published value of ``prediction`` is finite.

    One sum: NaN and Inf propagate through it; finite values so large that their sum overflows (beyond 1e308,
    no movement's) count as not finite too.
    """
    return math.isfinite(prediction.mean.sum() + prediction.variance.sum() + prediction.contributions.sum()
                         + prediction.scale.sum() + prediction.shift.sum() + prediction.time.sum()
                         + prediction.duration + prediction.duration_std + prediction.speed)


def _try_predictor(predictor, library: ProMPLibrary) -> None:
    """Feed ``predictor`` the mean of the library's first primitive at time 0 once, then reset it.

    Raises
    ------
    ValueError
        When it refuses or fails on that sample, or its prediction is not finite.
    """
    start, _ = library.primitives[0].trajectory(library.basis, [0.0])
    try:
        finite = _finite(predictor.observe(0.0, start[0]))
    except Exception as error:                         # the predictor's, whatever it is
        raise ValueError(f"the {predictor.method} predictor fails on the library's start: "
                         f"{type(error).__name__}: {error}") from None
    finally:
        predictor.reset()
    if not finite:
        raise ValueError(f"the {predictor.method} predictor gives a non-finite prediction at the library's start")


def _too_soon(stamp: float, last: float | None, rate: float) -> bool:
    """Whether ``stamp`` comes less than 1 / ``rate`` after ``last`` (never when ``rate`` is 0)."""
    return rate > 0 and last is not None and stamp - last < 1.0 / rate - _RATE_TOLERANCE
