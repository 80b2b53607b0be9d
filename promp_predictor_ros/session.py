"""Everything the predictor node does that is not ROS: one movement after another.

A :class:`PredictionSession` turns a stream of stamped samples into core
predictions. It decides when a movement starts and ends, maps time to phase,
drops bad samples with a reason, limits the publish rate and applies live
parameter changes. The ROS node (:mod:`promp_predictor_ros.node`) and the
offline bag replay both feed their messages through :meth:`PredictionSession.step_message`,
so for the same samples they produce the same predictions.

Nothing here imports rclpy: messages are read by attribute (``msg.header.stamp.sec``,
``msg.name``, ``msg.position``, ``msg.point.x``), which rclpy messages and the
messages decoded from a bag by mcap-ros2-support or rosbags all have.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from .core import METHODS, PARAMETERS, LibraryFormatError, Method, ParameterSpec, ProMPLibrary, make_predictor
from .core.predictors import Prediction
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
    LENGTH_MISMATCH = "length_mismatch"
    DOF_MISMATCH = "dof_mismatch"
    STAMP_NOT_INCREASING = "stamp_not_increasing"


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
        StartMode.MOTION: "a movement starts when the speed exceeds start_speed after a rest (the last rest "
                          "sample is its phase 0) and ends after rest_time below start_speed",
    },
}

#: Numeric parameters of the session (the predictor's own are in ``core.PARAMETERS``).
SESSION_PARAMETERS = (
    ParameterSpec("duration", 0.0, 0.0, 86400.0,
                  "movement duration in seconds that maps time to phase; 0 uses the library's "
                  "mean duration"),
    ParameterSpec("start_speed", 0.05, 0.0, 1e6,
                  "speed (Euclidean norm over the DoFs, input units per second) above which a movement "
                  "starts, and below which the body rests, in start_mode 'motion'", low_open=True),
    ParameterSpec("rest_time", 0.5, 0.0, 3600.0,
                  "seconds below start_speed that end a movement in start_mode 'motion'", low_open=True),
    ParameterSpec("overrun", 0.2, 0.0, 10.0,
                  "a movement ends when its phase passes 1 + overrun"),
    ParameterSpec("publish_rate", 0.0, 0.0, 100000.0,
                  "most predictions published per second of stamp time; 0 publishes after every sample"),
    ParameterSpec("display_rate", 10.0, 0.0, 100000.0,
                  "most trajectory, path and marker messages per second of stamp time (they cost far more "
                  "to build than the arrays); 0 sends them with every published prediction"),
    ParameterSpec("band_sigma", 2.0, 0.0, 100.0,
                  "half-width of the lower/upper band in standard deviations"),
)

#: Every numeric parameter a session accepts: its own and both predictors' (shared ones once).
NUMERIC_PARAMETERS = {spec.name: spec for spec in SESSION_PARAMETERS}
for _method in METHODS:
    NUMERIC_PARAMETERS.update({spec.name: spec for spec in PARAMETERS[_method]})

#: Why a sample can be dropped.
DROP_REASONS = {
    DropReason.NON_FINITE: "a value or the stamp is NaN or Inf",
    DropReason.MISSING_JOINT: "a configured joint is not in the JointState",
    DropReason.LENGTH_MISMATCH: "the JointState's names and positions differ in length",
    DropReason.DOF_MISMATCH: "the sample has a different number of values than the library has DoFs",
    DropReason.STAMP_NOT_INCREASING: "the stamp is not later than the previous sample's",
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
        ``length_mismatch`` or ``missing_joint``.
    """
    if len(names) != len(positions):
        raise SampleError(DropReason.LENGTH_MISMATCH, f"JointState has {len(names)} names and "
                                             f"{len(positions)} positions")
    values = np.asarray(positions, dtype=float)
    if not joint_names:
        return values
    index = {name: i for i, name in enumerate(names)}
    missing = [name for name in joint_names if name not in index]
    if missing:
        raise SampleError(DropReason.MISSING_JOINT, f"JointState lacks joint(s) {', '.join(missing)} "
                                           f"(has {', '.join(names) or 'none'})")
    return values[[index[name] for name in joint_names]]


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
    prediction : Prediction or None
        The core's prediction after this sample (processed or published).
    phase : float or None
        The sample's phase in the movement.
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
    """

    status: Status
    prediction: Prediction | None = None
    phase: float | None = None
    reason: DropReason | None = None
    detail: str = ""
    display: bool = False
    started: bool = False
    ended: EndReason | None = None

    @property
    def publish(self) -> bool:
        return self.status == Status.PUBLISHED


class _History:
    """The current movement's samples, kept to rebuild the predictor when method or duration change."""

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


class PredictionSession:
    """Movements, phase, bad samples and live parameters around one core predictor.

    Parameters
    ----------
    library : ProMPLibrary
    input_type : InputType
        What :meth:`step_message` reads.
    joint_names : sequence of str
        For ``joint_state``: distinct joints to pick, in this order; empty takes
        the library's DoF names when a message has them all, else all of its
        joints in message order (:meth:`default_joints`). When given, there
        must be one per library DoF.
    point_axes : str
        For ``point``: the coordinates to pick, e.g. ``'xy'``; one per library DoF.
    **parameters
        ``method``, ``start_mode``, any of :data:`SESSION_PARAMETERS` and any
        predictor parameter of either method (``core.PARAMETERS``); the rest
        take their defaults. Predictor parameters of the other method are kept
        for when ``method`` switches.

    Notes
    -----
    Phase is ``(stamp - start) / duration`` with ``start`` the stamp of the
    movement's first sample and ``duration`` the ``duration`` parameter, or the
    library's mean duration when it is 0. A movement ends at the first sample
    whose phase exceeds ``1 + overrun`` (and, in start mode ``motion``, after
    ``rest_time`` at rest); that sample is not part of it. Speed is the norm of
    the difference of consecutive samples over their stamp difference.

    The publish- and display-rate limits count stamp time, not wall time, so
    that a replay at any speed publishes the same predictions; the first
    prediction of a movement is always published and displayed. Every processed sample updates the
    predictor, published or not.
    """

    def __init__(self, library: ProMPLibrary, input_type: InputType | str = InputType.JOINT_STATE, joint_names=(),
                 point_axes: str = "xy", **parameters):
        if input_type not in tuple(InputType):
            raise ValueError(f"input_type must be one of {', '.join(InputType)}, got {input_type!r}")
        self.input_type = InputType(input_type)
        self.joint_names = check_joint_names(joint_names)
        self.point_axes = check_point_axes(point_axes) if self.input_type == InputType.POINT else point_axes
        self._check_input_fits(library)
        self.library = library
        self._data_scale = float(library.data_scale().max())
        self._library_duration = library.duration      # a mean over the primitives: not once per sample
        self.parameters = {"method": Method.LIBRARY, "start_mode": StartMode.SERVICE}
        self.parameters.update({name: spec.default for name, spec in NUMERIC_PARAMETERS.items()})
        self.counts = {"received": 0, "processed": 0, "published": 0, "idle": 0, "movements": 0}
        self.drops = dict.fromkeys(DROP_REASONS, 0)
        self._predictor = None
        self._history = _History(library.n_dofs)
        self.movement_start = None
        self.configure(**parameters)
        self.reset()

    # ------------------------------------------------------------------ queries
    @property
    def method(self) -> Method:
        return self.parameters["method"]

    @property
    def predictor(self):
        """The core predictor (LibraryPredictor or BaselinePredictor) in use."""
        return self._predictor

    @property
    def duration(self) -> float:
        """Seconds that span phase 0 to 1."""
        return self.parameters["duration"] or self._library_duration

    @property
    def data_scale(self) -> float:
        """The largest per-DoF range of the library (sizes lines and lanes of the markers)."""
        return self._data_scale

    @property
    def in_movement(self) -> bool:
        return self.movement_start is not None

    def band(self, prediction: Prediction) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper band, mean -/+ ``band_sigma`` standard deviations, each (T, D)."""
        half_width = self.parameters["band_sigma"] * np.sqrt(prediction.variance)
        return prediction.mean - half_width, prediction.mean + half_width

    def predictor_parameters(self, method: Method | str | None = None) -> dict:
        """The current values of the parameters of ``method`` (default: the method in use)."""
        return {spec.name: self.parameters[spec.name] for spec in PARAMETERS[method or self.method]}

    # ------------------------------------------------------------ configuration
    def configure(self, **changes) -> None:
        """Change parameters live; every value is checked first and none changes if one is invalid.

        A change of ``method`` or ``duration`` rebuilds the predictor and feeds
        it the current movement's samples again, so the movement goes on.

        Raises
        ------
        ValueError
            Naming the parameter and its range or choices, or the core's reason.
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
        method = merged["method"]
        core_values = {spec.name: merged[spec.name] for spec in PARAMETERS[method]}
        rebuild = (self._predictor is None or method != self.method
                   or merged["duration"] != self.parameters["duration"])
        if rebuild:
            predictor = make_predictor(method, self.library, **core_values)
            if self._predictor is not None:
                self._replay_history(predictor, merged["duration"] or self._library_duration)
            self._predictor = predictor
        else:
            self._predictor.configure(**core_values)
        self.parameters = merged
        if not self.in_movement and merged["start_mode"] == StartMode.FIRST_SAMPLE:
            self._armed = True

    def reload_library(self, path) -> ProMPLibrary:
        """Load the library at ``path`` and use it from the next sample on, starting over.

        The current movement ends (as with :meth:`reset`). When the file is
        invalid, or does not fit the input (DoF count, or a predictor cannot be
        built from it with the current parameters), the old library stays.

        Raises
        ------
        LibraryFormatError
            Naming the file and what is wrong with it.
        """
        library = ProMPLibrary.load(path)
        try:
            self._check_input_fits(library)
            predictor = make_predictor(self.method, library, **self.predictor_parameters())
        except ValueError as error:
            raise LibraryFormatError(f"{path}: {error}") from None
        self.library, self._predictor = library, predictor
        self._data_scale = float(library.data_scale().max())
        self._library_duration = library.duration
        self._history = _History(library.n_dofs)
        self.reset()
        return library

    def _check_input_fits(self, library: ProMPLibrary) -> None:
        selected = self.joint_names if self.input_type == InputType.JOINT_STATE else self.point_axes
        if selected and len(selected) != library.n_dofs:
            what = "joint_names" if self.input_type == InputType.JOINT_STATE else "point_axes"
            raise ValueError(f"{what} selects {len(selected)} values ({', '.join(selected)}), the library has "
                             f"{library.n_dofs} DoFs ({', '.join(library.dof_names)})")

    def _replay_history(self, predictor, duration: float) -> None:
        history = self._history
        if not self.in_movement:
            return
        phases = (history.stamps[:history.size] - self.movement_start) / duration
        for phase, values in zip(phases, history.values[:history.size]):
            predictor.update(phase, values)

    # ---------------------------------------------------------------- movements
    def reset(self) -> None:
        """End the movement under way and forget the last sample; the next movement starts afresh.

        In start modes ``service`` and ``first_sample`` the next sample starts
        it; in ``motion`` the next motion after a rest does. Counters are kept.
        In ``motion`` the last rest sample is fed as the movement's phase 0 (it
        was counted ``idle`` when it arrived).
        """
        self._end_movement()
        self._armed = True
        self._last_stamp = None
        self._last_values = None
        self._last_speed = None

    def _start_movement(self, stamp: float) -> None:
        self._predictor.reset()
        self._history.clear()
        self.movement_start = stamp
        self._last_publish = None
        self._last_display = None
        self._last_moving = stamp
        self.counts["movements"] += 1

    def _end_movement(self) -> None:
        self.movement_start = None
        self._armed = self.parameters["start_mode"] == StartMode.FIRST_SAMPLE

    # ------------------------------------------------------------------ samples
    def extract(self, message) -> tuple[float, np.ndarray]:
        """Stamp (s) and values of a JointState or PointStamped message, as configured.

        Raises
        ------
        SampleError
        """
        stamp = stamp_seconds(message.header.stamp)
        if self.input_type == InputType.JOINT_STATE:
            return stamp, joint_positions(message.name, message.position,
                                          self.joint_names or self.default_joints(message.name))
        return stamp, point_coordinates(message.point, self.point_axes)

    def default_joints(self, names) -> tuple:
        """The joints picked when ``joint_names`` is empty: the library's DoFs when the message has
        them all (extra joints such as a gripper's are left out), else every joint in message order."""
        dofs = self.library.dof_names
        return dofs if set(dofs) <= set(names) else ()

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

    def _drop(self, reason: DropReason, detail: str) -> Outcome:
        self.drops[reason] += 1
        return Outcome(Status.DROPPED, reason=reason, detail=detail)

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
        if not (np.isfinite(stamp) and np.all(np.isfinite(values))):
            return self._drop(DropReason.NON_FINITE,
                              f"sample at stamp {stamp!r} contains NaN or Inf: {values.tolist()}")
        if self._last_stamp is not None and stamp <= self._last_stamp:
            return self._drop(DropReason.STAMP_NOT_INCREASING,
                              f"stamp {stamp:.9f} s is not after the previous {self._last_stamp:.9f} s "
                              "(call ~/reset after a restart)")
        previous_stamp, previous_values, previous_speed = self._last_stamp, self._last_values, self._last_speed
        speed = (None if previous_stamp is None
                 else float(np.linalg.norm(values - previous_values)) / (stamp - previous_stamp))
        self._last_stamp, self._last_values, self._last_speed = stamp, values, speed

        motion = self.parameters["start_mode"] == StartMode.MOTION
        start_speed = self.parameters["start_speed"]
        ended = None
        if self.in_movement:
            if speed is not None and speed > start_speed:
                self._last_moving = stamp
            if (stamp - self.movement_start) / self.duration > 1.0 + self.parameters["overrun"]:
                ended = EndReason.OVERRUN
            elif motion and stamp - self._last_moving >= self.parameters["rest_time"]:
                ended = EndReason.REST
            if ended:
                self._end_movement()

        started = False
        if not self.in_movement:
            if motion:
                rested = previous_speed is not None and previous_speed <= start_speed
                if not (rested and speed > start_speed):
                    self.counts["idle"] += 1
                    return Outcome(Status.IDLE, ended=ended)
                self._start_movement(previous_stamp)
                self._feed(previous_stamp, previous_values)
            elif self._armed:
                self._start_movement(stamp)
            else:
                self.counts["idle"] += 1
                return Outcome(Status.IDLE, ended=ended)
            started = True

        phase, prediction = self._feed(stamp, values)
        self.counts["processed"] += 1
        if _too_soon(stamp, self._last_publish, self.parameters["publish_rate"]):
            return Outcome(Status.PROCESSED, prediction, phase, started=started, ended=ended)
        self._last_publish = stamp
        self.counts["published"] += 1
        display = not _too_soon(stamp, self._last_display, self.parameters["display_rate"])
        if display:
            self._last_display = stamp
        return Outcome(Status.PUBLISHED, prediction, phase, display=display, started=started, ended=ended)

    def _feed(self, stamp: float, values: np.ndarray) -> tuple[float, Prediction]:
        phase = (stamp - self.movement_start) / self.duration
        self._history.append(stamp, values)
        return phase, self._predictor.update(phase, values)


def _too_soon(stamp: float, last: float | None, rate: float) -> bool:
    """Whether ``stamp`` comes less than 1 / ``rate`` after ``last`` (never when ``rate`` is 0)."""
    return rate > 0 and last is not None and stamp - last < 1.0 / rate - _RATE_TOLERANCE
