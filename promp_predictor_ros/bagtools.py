"""rosbag2 (mcap) bags: observations and demonstrations in, predictions out.

Bags are rosbag2 folders (``metadata.yaml`` and one ``.mcap`` file, zstd
chunks) written and read with ``rosbags`` and the ROS 2 Jazzy message
definitions, so ``ros2 bag play``, Foxglove and PlotJuggler open them. A bare
``.mcap`` file is read too.

Observations are ``sensor_msgs/msg/JointState`` (DoFs named by the joint
names) or ``geometry_msgs/msg/PointStamped`` (DoFs ``x``, ``y``, ``z``); their
time is the header stamp.

Movement markers
----------------
A marker topic (``std_msgs/msg/String``, recorded beside the observations)
says where movements are:

* ``start:<primitive>`` -- a movement of ``<primitive>`` begins with the first
  observation logged at or after the marker; a movement still open ends with
  the last observation logged before it;
* ``end`` -- the open movement ends with the last observation logged at or
  before the marker. Without ``end`` a movement runs to the next ``start`` or
  to the end of the bag.

Markers and observations are ordered by their log (receive) times, the one
clock both topics share; ``String`` has no header.

Replay
------
:func:`replay_offline` feeds a bag through the node's own logic
(:class:`SessionReplay`, a :class:`~promp_predictor_ros.session.PredictionSession`
configured from the node's parameters) and writes every prediction on the
node's topics and types. :func:`~promp_predictor_ros.live_replay.replay_live`
publishes a bag to a running node at its recorded timing and records what the
node publishes. Both reset the movement at each ``start:`` marker (offline the
session, live the node's ``~/reset`` service), so for the same bag they give
the same predictions. ``promp-predictor replay``
(:mod:`promp_predictor_ros.replay_command`) runs either.

Nothing here imports rclpy: bags are read and written with rosbags, and the
prediction messages of the offline replay are built with the ROS message
packages (``std_msgs`` ..., which import without rclpy) and converted to
rosbags messages (:func:`from_rclpy`).
"""

from __future__ import annotations

import math
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from operator import attrgetter
from pathlib import Path

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore
from scipy.ndimage import maximum_filter1d

from .core import ProMPLibrary
from .core.learning import LEARNING_PARAMETERS
from .messages import prediction_messages
from .node_interface import LIVE_ONLY_PARAMETERS
from .node_interface import PREDICTION_TOPICS as NODE_PREDICTION_TOPICS
from .session import NUMERIC_PARAMETERS, PredictionSession, check_joint_names, stamp_seconds

#: Message definitions of ROS 2 Jazzy, used for every bag read or written.
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

JOINT_STATE = "sensor_msgs/msg/JointState"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
STRING = "std_msgs/msg/String"
OBSERVATION_TYPES = (JOINT_STATE, POINT_STAMPED)
POINT_AXES = ("x", "y", "z")

MARKER_START = "start:"
MARKER_END = "end"

#: rosbag2 metadata version written (the one of ROS 2 Jazzy's rosbag2).
BAG_VERSION = 9


class BagError(ValueError):
    """A bag, topic or message that cannot be used; the message names which."""


@dataclass(frozen=True)
class Observation:
    """One observation message as plain data.

    Attributes
    ----------
    log_time : int
        Time the message was logged in the bag, ns.
    stamp : float
        Header stamp, s.
    names : tuple of str
        Joint names, or ``("x", "y", "z")`` for a point.
    values : ndarray, shape (len(names),)
        Joint positions, or the point's coordinates.
    frame_id : str
        Header frame.
    """

    log_time: int
    stamp: float
    names: tuple
    values: np.ndarray
    frame_id: str


@dataclass(frozen=True)
class MovementMarker:
    """One ``std_msgs/String`` of a marker topic: its log time (ns) and text."""

    log_time: int
    text: str


@dataclass(frozen=True)
class Movement:
    """One movement cut out of a bag: consecutive observations of one primitive.

    Attributes
    ----------
    primitive : str
    log_times : ndarray of int, shape (T,)
        Log times in ns.
    stamps : ndarray, shape (T,)
        Header stamps in s.
    values : ndarray, shape (T, D)
    """

    primitive: str
    log_times: np.ndarray
    stamps: np.ndarray
    values: np.ndarray


# ------------------------------------------------------------------- reading
@contextmanager
def open_bag(bag) -> Iterator[Reader]:
    """Open a rosbag2 folder or ``.mcap`` file for reading; errors become :class:`BagError`."""
    path = Path(bag)
    if not path.exists():
        raise BagError(f"{path}: no such bag (expected a rosbag2 folder with metadata.yaml, or an .mcap file)")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise BagError(f"{path}: a folder without metadata.yaml, not a rosbag2 bag")
    try:
        reader = Reader(path)
        reader.open()
    except (ReaderError, OSError, KeyError, ValueError) as error:
        raise BagError(f"{path}: not a readable rosbag2 bag ({' '.join(str(error).split())})") from None
    try:
        yield reader
    finally:
        reader.close()


def topic_types(bag) -> dict:
    """Every topic of the bag and its message type."""
    with open_bag(bag) as reader:
        return {topic: info.msgtype for topic, info in reader.topics.items()}


def _require_topic(bag, types: dict, topic: str, allowed: Sequence[str]) -> str:
    """The message type of ``topic`` in ``types``; BagError when it is missing or not one of ``allowed``."""
    if topic not in types:
        known = ", ".join(f"{t} ({m})" for t, m in types.items()) or "none"
        raise BagError(f"{bag}: no topic '{topic}' (topics: {known})")
    if types[topic] not in allowed:
        raise BagError(f"{bag}: topic '{topic}' is {types[topic]}, expected {' or '.join(allowed)}")
    return types[topic]


def observation_topic(bag) -> str:
    """The one JointState or PointStamped topic of the bag (BagError when there is none or several)."""
    topics = [topic for topic, msgtype in topic_types(bag).items() if msgtype in OBSERVATION_TYPES]
    if len(topics) != 1:
        raise BagError(f"{bag}: {'no' if not topics else len(topics)} JointState or PointStamped topics"
                       f"{' (' + ', '.join(topics) + ')' if topics else ''}; name one with --topic")
    return topics[0]


def _deserialize(connection, rawdata: bytes, index: int):
    try:
        return TYPESTORE.deserialize_cdr(rawdata, connection.msgtype)
    except SerdeError as error:
        raise BagError(f"topic '{connection.topic}' message {index}: cannot be decoded ({error})") from None


def to_observation(msgtype: str, message, log_time: int) -> Observation:
    """A deserialized JointState or PointStamped as an :class:`Observation`."""
    header = message.header
    stamp = stamp_seconds(header.stamp)
    if msgtype == JOINT_STATE:
        return Observation(log_time, stamp, tuple(message.name),
                           np.asarray(message.position, dtype=float), header.frame_id)
    point = message.point
    return Observation(log_time, stamp, POINT_AXES, np.array([point.x, point.y, point.z]), header.frame_id)


def raw_messages(bag, topics: Sequence[str]) -> Iterator:
    """(connection, log_time, rawdata, message) of ``topics`` in log-time order, the message deserialized."""
    with open_bag(bag) as reader:
        connections = [c for c in reader.connections if c.topic in topics]
        for index, (connection, log_time, rawdata) in enumerate(reader.messages(connections=connections)):
            yield connection, log_time, rawdata, _deserialize(connection, rawdata, index)


def read_events(bag, topic: str, marker_topic: str | None = None) -> Iterator:
    """Observations of ``topic`` and markers of ``marker_topic`` in log-time order.

    Yields
    ------
    Observation or MovementMarker
    """
    types = topic_types(bag)
    _require_topic(bag, types, topic, OBSERVATION_TYPES)
    if marker_topic is not None:
        _require_topic(bag, types, marker_topic, (STRING,))
    for connection, log_time, _, message in raw_messages(bag, [t for t in (topic, marker_topic) if t]):
        if connection.topic == topic:
            yield to_observation(connection.msgtype, message, log_time)
        else:
            yield MovementMarker(log_time, message.data)


def read_observations(bag, topic: str) -> list:
    """Every message of a JointState or PointStamped topic as an :class:`Observation`."""
    return list(read_events(bag, topic))


def read_markers(bag, topic: str) -> list:
    """Every message of a ``std_msgs/String`` topic as a :class:`MovementMarker`."""
    _require_topic(bag, topic_types(bag), topic, (STRING,))
    return [MovementMarker(log_time, message.data) for _, log_time, _, message in raw_messages(bag, [topic])]


def read_multi_arrays(bag, topic: str) -> list:
    """Every ``std_msgs/Float64MultiArray`` of ``topic`` as an ndarray shaped by its layout's dimensions."""
    _require_topic(bag, topic_types(bag), topic, ("std_msgs/msg/Float64MultiArray",))
    return [np.asarray(message.data).reshape([dim.size for dim in message.layout.dim])
            for _, _, _, message in raw_messages(bag, [topic])]


def select_values(observation: Observation, dof_names: Sequence[str]) -> np.ndarray:
    """The observation's values of ``dof_names``, in that order (ValueError naming a missing one)."""
    if len(observation.names) != observation.values.size:
        raise ValueError(f"{len(observation.names)} names but {observation.values.size} values")
    if observation.names == tuple(dof_names):
        return observation.values
    index = {name: i for i, name in enumerate(observation.names)}
    missing = [name for name in dof_names if name not in index]
    if missing:
        raise ValueError(f"no {', '.join(missing)} among {', '.join(observation.names) or 'no names'}")
    return observation.values[[index[name] for name in dof_names]]


def observation_series(observations: Sequence[Observation], dof_names: Sequence[str] | None = None):
    """Stack observations into arrays.

    Parameters
    ----------
    observations : sequence of Observation
    dof_names : sequence of str, optional
        DoFs to pick, in order (default: the names of the first observation).

    Returns
    -------
    log_times : ndarray of int, shape (N,)
    stamps : ndarray, shape (N,)
    values : ndarray, shape (N, D)
    dof_names : list of str
    """
    if not observations:
        raise BagError("no observations")
    dof_names = list(observations[0].names if dof_names is None else dof_names)
    values = np.empty((len(observations), len(dof_names)))
    for k, observation in enumerate(observations):
        try:
            values[k] = select_values(observation, dof_names)
        except ValueError as error:
            raise BagError(f"observation {k} (stamp {observation.stamp:.9f} s): {error}") from None
    log_times = np.array([o.log_time for o in observations], dtype=np.int64)
    stamps = np.array([o.stamp for o in observations])
    return log_times, stamps, values, dof_names


# ------------------------------------------------------------ movement split
#: The node's defaults for start_mode 'motion': ``train --bag`` splits at rests by the node's rule.
REST_TIME = NUMERIC_PARAMETERS["rest_time"].default
START_SPEED = NUMERIC_PARAMETERS["start_speed"].default
#: A rest speed chosen from the data is this many times its noise floor (when that is above START_SPEED).
#: The floor, the fastest step of the stillest window, is below most rests' fastest steps: in pure Gaussian
#: noise, ten rests of two windows each, their fastest step is within 3.4 x the floor in 99 % of draws for
#: one DoF at 25 samples a window, and within less for more DoFs or samples.
NOISE_MARGIN = 4.0


def step_speeds(stamps: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Speed of each step between consecutive samples, as the node measures it.

    The norm of the value change over the stamp change; a change at an
    unchanged stamp (or a NaN) counts as infinitely fast, no change as 0.
    BagError when the stamps go backwards.
    """
    dt = np.diff(stamps)
    if np.any(dt < 0):
        k = int(np.argmax(dt < 0)) + 1
        raise BagError(f"stamps go backwards at observation {k} ({stamps[k]:.9f} s after {stamps[k - 1]:.9f} s)")
    step = np.linalg.norm(np.diff(values, axis=0), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        speeds = np.where(dt > 0, step / dt, np.where(step > 0, np.inf, 0.0))
    return np.where(np.isnan(speeds), np.inf, speeds)


def speed_noise_floor(stamps: np.ndarray, speeds: np.ndarray, rest_time: float) -> float | None:
    """The fastest step of the stillest ``rest_time`` seconds of a series.

    Over every window of as many steps as ``rest_time`` spans at the median
    sample interval, the largest of :func:`step_speeds`; the floor is the
    smallest of these. Sensor noise moves a body at rest about that fast, so a
    rest speed below it finds no rest. None when the series is shorter than a window.
    """
    dt = np.diff(stamps)
    intervals = dt[dt > 0]
    if intervals.size == 0:
        return None
    window = max(1, int(round(rest_time / float(np.median(intervals)))))
    if speeds.size < window:
        return None
    # Window k covers steps k .. k + window - 1.
    window_max = maximum_filter1d(speeds, size=window, origin=-(window // 2))[:speeds.size - window + 1]
    return float(window_max.min())


def rest_speed_above_noise(noise_floor: float | None) -> float:
    """The rest speed used when none is given: the node's ``start_speed`` default, or
    NOISE_MARGIN x the noise floor when that is higher."""
    return max(START_SPEED, NOISE_MARGIN * (noise_floor or 0.0))


@dataclass(frozen=True)
class RestSplit:
    """A series split at rests (:func:`split_at_rests`), and the rule that split it.

    Attributes
    ----------
    segments : list of slice
        One per movement, into the samples.
    rest_time, rest_speed : float
        A rest: ``rest_time`` seconds of steps no faster than ``rest_speed``.
    noise_floor : float or None
        :func:`speed_noise_floor` of the series.
    estimated : bool
        ``rest_speed`` was chosen by :func:`rest_speed_above_noise`, not given.
    """

    segments: list
    rest_time: float
    rest_speed: float
    noise_floor: float | None
    estimated: bool

    @property
    def description(self) -> str:
        """The rule in words, e.g. ``rests of 0.5 s at or below 0.05/s (the node's start_speed; ...)``."""
        floor = "none measured" if self.noise_floor is None else f"{self.noise_floor:.3g}/s"
        if not self.estimated:
            how = f"given; noise floor {floor}"
        elif self.rest_speed > START_SPEED:
            how = (f"{NOISE_MARGIN:g} x the noise floor {floor}; the node's start_mode 'motion' needs "
                   f"start_speed this high too")
        else:
            how = f"the node's start_speed; noise floor {floor}"
        return f"rests of {self.rest_time:g} s at or below {self.rest_speed:.3g}/s ({how})"


def split_at_rests(stamps: np.ndarray, values: np.ndarray, rest_time: float = REST_TIME,
                   rest_speed: float | None = None) -> RestSplit:
    """Split a series into the movements between its rests, as the node's start_mode 'motion' does.

    A rest is a run of steps all no faster (:func:`step_speeds`) than
    ``rest_speed`` that lasts at least ``rest_time`` seconds; the first and
    last samples also bound movements. A movement runs from the last sample of
    one rest to the first sample of the next, so it starts and ends at rest;
    shorter pauses stay inside it.

    Parameters
    ----------
    stamps : ndarray, shape (N,)
    values : ndarray, shape (N, D)
    rest_time : float
        Seconds (default: the node's ``rest_time``).
    rest_speed : float, optional
        Units of the values per second (default: :func:`rest_speed_above_noise`).

    Returns
    -------
    RestSplit
    """
    if not 0 < rest_time < math.inf or (rest_speed is not None and not 0 < rest_speed < math.inf):
        raise BagError(f"rest_time and rest_speed must be finite and > 0, got {rest_time} and {rest_speed}")
    speeds = step_speeds(stamps, values)
    noise_floor = speed_noise_floor(stamps, speeds, rest_time)
    estimated = rest_speed is None
    if estimated:
        rest_speed = rest_speed_above_noise(noise_floor)
    # Runs of still steps: step j joins samples j and j+1.
    edges = np.diff(np.concatenate([[0], (speeds <= rest_speed).astype(np.int8), [0]]))
    run_starts, run_ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)   # samples [start, end]
    long = (stamps[run_ends] - stamps[run_starts]) >= rest_time
    bounded = (run_starts == 0) | (run_ends == len(stamps) - 1)
    rests = [(a, b) for a, b, keep in zip(run_starts, run_ends, long | bounded) if keep]
    boundaries = [(0, 0)] + rests + [(len(stamps) - 1, len(stamps) - 1)]
    segments = []
    for (_, previous_end), (next_start, _) in zip(boundaries[:-1], boundaries[1:]):
        if next_start > previous_end:
            segments.append(slice(int(previous_end), int(next_start) + 1))
    return RestSplit(segments, float(rest_time), float(rest_speed), noise_floor, estimated)


def marker_segments(log_times: np.ndarray, markers: Sequence[MovementMarker]) -> list:
    """Movements named by markers (see the module docstring).

    Returns
    -------
    list of (str, slice)
        Primitive name and index range of each movement with at least two samples.
    """
    segments, open_name, open_start = [], None, 0

    def close(stop):
        if open_name is not None and stop - open_start >= 2:
            segments.append((open_name, slice(open_start, stop)))

    for k, marker in enumerate(markers):
        text = marker.text.strip()
        if text.startswith(MARKER_START) and text[len(MARKER_START):].strip():
            first_after = int(np.searchsorted(log_times, marker.log_time, side="left"))
            close(first_after)
            open_name, open_start = text[len(MARKER_START):].strip(), first_after
        elif text == MARKER_END:
            close(int(np.searchsorted(log_times, marker.log_time, side="right")))
            open_name = None
        else:
            raise BagError(f"marker {k} is {marker.text!r}, expected '{MARKER_START}<primitive>' or "
                           f"'{MARKER_END}'")
    close(len(log_times))
    return segments


@dataclass(frozen=True)
class BagMovements:
    """The movements cut out of a bag (:func:`split_bag`) and how they were found.

    Attributes
    ----------
    movements : list of Movement
        In bag order.
    dof_names : list of str
    topic : str
        The observation topic.
    rest_split : RestSplit or None
        The rule, when split at rests; None when split by markers.
    marked : dict of str to int
        Movements per marker topic: the one split by, or, when split at rests,
        every ``std_msgs/String`` topic of the bag that holds markers.
    """

    movements: list
    dof_names: list
    topic: str
    rest_split: RestSplit | None
    marked: dict


def _marked_movements(bag, log_times: np.ndarray) -> dict:
    """Movements per String topic of the bag whose messages are all markers."""
    marked = {}
    for topic, msgtype in topic_types(bag).items():
        if msgtype != STRING:
            continue
        try:
            marked[topic] = len(marker_segments(log_times, read_markers(bag, topic)))
        except BagError:
            continue                                  # a String topic of something else
    return marked


def split_bag(bag, topic: str | None = None, marker_topic: str | None = None, rest_time: float = REST_TIME,
              rest_speed: float | None = None, primitive: str = "movement",
              dof_names: Sequence[str] | None = None) -> BagMovements:
    """Cut a bag's observations into movements, by markers or at rests.

    Parameters
    ----------
    bag : path
        rosbag2 folder or ``.mcap`` file.
    topic : str, optional
        JointState or PointStamped topic (default: the bag's only one).
    marker_topic : str, optional
        ``std_msgs/String`` topic of movement markers; without it movements are
        split at rests (:func:`split_at_rests`) and all named ``primitive``.
    rest_time, rest_speed : float
        Rest detection, as for :func:`split_at_rests` (``rest_speed`` None: chosen
        above the bag's noise floor).
    primitive : str
        Name of the movements split at rests.
    dof_names : sequence of str, optional
        DoFs to pick and their order (default: the first message's names).

    Returns
    -------
    BagMovements
    """
    topic = topic or observation_topic(bag)
    events = list(read_events(bag, topic, marker_topic))
    observations = [e for e in events if isinstance(e, Observation)]
    if not observations:
        raise BagError(f"{bag}: topic '{topic}' has no messages")
    log_times, stamps, values, dof_names = observation_series(observations, dof_names)
    rest_split = None
    if marker_topic is None:
        rest_split = split_at_rests(stamps, values, rest_time, rest_speed)
        named = [(primitive, s) for s in rest_split.segments]
        marked = _marked_movements(bag, log_times)
    else:
        markers = [e for e in events if isinstance(e, MovementMarker)]
        try:
            named = marker_segments(log_times, markers)
        except BagError as error:
            raise BagError(f"{bag}: topic '{marker_topic}': {error}") from None
        marked = {marker_topic: len(named)}
    movements = [Movement(name, log_times[s], stamps[s], values[s]) for name, s in named]
    if not movements:
        how = f"markers on '{marker_topic}'" if marker_topic else rest_split.description
        raise BagError(f"{bag}: no movements found on '{topic}' (split by {how})")
    return BagMovements(movements, dof_names, topic, rest_split, marked)


def movements_from_bag(bag, topic: str | None = None, marker_topic: str | None = None, rest_time: float = REST_TIME,
                       rest_speed: float | None = None, primitive: str = "movement",
                       dof_names: Sequence[str] | None = None):
    """The movements of a bag and its DoF names (:func:`split_bag`, which also says how they were found).

    Returns
    -------
    movements : list of Movement
        In bag order.
    dof_names : list of str
    """
    found = split_bag(bag, topic, marker_topic, rest_time, rest_speed, primitive, dof_names)
    return found.movements, found.dof_names


def group_demos(movements: Sequence[Movement]):
    """Movements as demonstrations for :meth:`ProMPLibrary.train`.

    Returns
    -------
    demos : dict of str to list of ndarray (T_j, D)
        Movements grouped by primitive, in bag order.
    timestamps : dict of str to list of ndarray (T_j,)
        Their header stamps in s.
    """
    demos, timestamps = {}, {}
    for movement in movements:
        demos.setdefault(movement.primitive, []).append(movement.values)
        timestamps.setdefault(movement.primitive, []).append(movement.stamps)
    return demos, timestamps


def demos_from_bag(bag, topic: str | None = None, marker_topic: str | None = None, rest_time: float = REST_TIME,
                   rest_speed: float | None = None, primitive: str = "movement",
                   dof_names: Sequence[str] | None = None):
    """Demonstrations for :meth:`ProMPLibrary.train` from a bag (:func:`split_bag`, :func:`group_demos`).

    Returns
    -------
    demos : dict of str to list of ndarray (T_j, D)
    timestamps : dict of str to list of ndarray (T_j,)
    dof_names : list of str
    """
    movements, dof_names = movements_from_bag(bag, topic, marker_topic, rest_time, rest_speed, primitive, dof_names)
    return (*group_demos(movements), dof_names)


# ------------------------------------------------------------------- writing
def _header(stamp_ns: int, frame_id: str):
    stamp_ns = int(stamp_ns)
    stamp = TYPESTORE.types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    return TYPESTORE.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)


def joint_state_message(stamp_ns: int, names: Sequence[str], positions, frame_id: str = ""):
    """A ``sensor_msgs/msg/JointState`` (rosbags type) with positions only, stamped ``stamp_ns``."""
    empty = np.empty(0, dtype=np.float64)
    return TYPESTORE.types[JOINT_STATE](header=_header(stamp_ns, frame_id), name=list(names),
                                        position=np.asarray(positions, dtype=np.float64),
                                        velocity=empty, effort=empty)


def point_stamped_message(stamp_ns: int, xyz, frame_id: str):
    """A ``geometry_msgs/msg/PointStamped`` (rosbags type), stamped ``stamp_ns``."""
    x, y, z = (float(v) for v in xyz)
    point = TYPESTORE.types["geometry_msgs/msg/Point"](x=x, y=y, z=z)
    return TYPESTORE.types[POINT_STAMPED](header=_header(stamp_ns, frame_id), point=point)


def string_message(text: str):
    """A ``std_msgs/msg/String`` (rosbags type)."""
    return TYPESTORE.types[STRING](data=text)


_NUMPY_TYPES = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "octet": np.uint8,
                "int8": np.int8, "uint8": np.uint8, "int16": np.int16, "uint16": np.uint16,
                "int32": np.int32, "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64,
                "float32": np.float32, "float64": np.float64}


def _ros_type_name(message) -> str:
    cls = type(message)
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


def _field_converter(node):
    """A function turning an rclpy field value into the rosbags value of type ``node``, or None to copy it."""
    kind, detail = node
    if kind == Nodetype.BASE:
        return None
    if kind == Nodetype.NAME:
        return _message_converter(detail)
    (element_kind, element_detail), _ = detail
    if element_kind == Nodetype.BASE and element_detail[0] in _NUMPY_TYPES:
        dtype = _NUMPY_TYPES[element_detail[0]]
        return lambda value: (np.frombuffer(value, dtype=np.uint8).copy() if isinstance(value, bytes)
                              else np.asarray(value, dtype=dtype))
    if element_kind == Nodetype.BASE:
        return list
    element = _field_converter((element_kind, element_detail))
    return lambda value: [element(item) for item in value]


_MESSAGE_CONVERTERS: dict = {}


def _message_converter(msgtype: str):
    if msgtype not in _MESSAGE_CONVERTERS:
        _, fields = TYPESTORE.fielddefs[msgtype]
        cls = TYPESTORE.types[msgtype]
        names = [name for name, _ in fields]
        converters = [_field_converter(node) for _, node in fields]
        if not any(converters):
            fields_of = attrgetter(*names)
            if len(names) == 1:
                def convert(message):
                    return cls(fields_of(message))
            else:
                def convert(message):
                    return cls(*fields_of(message))
        else:
            pairs = list(zip(names, converters))

            def convert(message):
                return cls(*[getattr(message, name) if f is None else f(getattr(message, name))
                             for name, f in pairs])
        _MESSAGE_CONVERTERS[msgtype] = convert
    return _MESSAGE_CONVERTERS[msgtype]


def from_rclpy(message):
    """Convert an rclpy message to the rosbags message of the same type, field by field.

    rclpy's serializer leaves the buffer longer than the message for types with
    empty sequences (e.g. JointState, JointTrajectory); rosbags refuses such
    data, so bags are written from rosbags messages. Converters are built once
    per type from the Jazzy definitions.
    """
    return _message_converter(_ros_type_name(message))(message)


class BagWriter:
    """Write a new rosbag2 bag (mcap, zstd chunks) topic by topic; use as a context manager.

    The bag is written into a temporary folder beside ``path`` and moved to ``path`` only when the
    ``with`` block ends without an error; an existing bag it replaces is removed only then. A failure
    leaves no partial output and the old bag as it was.

    Parameters
    ----------
    path : path
        Folder to create; it must not exist unless ``overwrite`` is set and it
        already holds a bag (a ``metadata.yaml``).
    overwrite : bool
        Replace an existing bag at ``path``.
    """

    def __init__(self, path, overwrite: bool = False):
        self.path = Path(path)
        if self.path.exists():
            is_bag = (self.path / "metadata.yaml").is_file()
            if not is_bag:
                raise BagError(f"{self.path} exists already and is not a rosbag2 folder; "
                               + ("not replacing it (--overwrite replaces bags only)" if overwrite
                                  else "remove it or choose another output"))
            if not overwrite:
                raise BagError(f"{self.path} exists already; choose another output or replace the bag with "
                               "--overwrite")
        self._connections = {}
        self.counts = {}
        self._staging = None
        self._writer = None

    def __enter__(self) -> BagWriter:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._staging = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.", suffix=".partial",
                                                  dir=self.path.parent))
            # Inside a folder of the bag's own name, so that its .mcap file is named as the bag.
            self._writer = Writer(self._staging / self.path.name, version=BAG_VERSION,
                                  storage_plugin=StoragePlugin.MCAP)
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            # A map rather than the null rosbags writes by default: rosbag2 reads custom_data as a map.
            self._writer.set_custom_data("written_by", "promp_predictor_ros.bagtools")
            self._writer.open()
        except (WriterError, OSError) as error:
            self._discard()
            raise BagError(f"{self.path}: cannot create the bag ({error})") from None
        return self

    def __exit__(self, exc_type, *exc_info) -> None:
        try:
            self._writer.close()
            if exc_type is None:
                self._commit()
        except (WriterError, OSError) as error:
            raise BagError(f"{self.path}: cannot write the bag ({error})") from None
        finally:
            self._discard()

    def _commit(self) -> None:
        """Move the complete bag to its path; the bag it replaces is removed once the new one is there."""
        old = None
        if self.path.exists():
            old = self._staging / ".replaced"
            self.path.rename(old)
        try:
            (self._staging / self.path.name).rename(self.path)
        except OSError:
            if old is not None:
                old.rename(self.path)
            raise

    def _discard(self) -> None:
        if self._staging is not None:
            shutil.rmtree(self._staging, ignore_errors=True)
            self._staging = None

    def _connection(self, topic: str, msgtype: str):
        key = (topic, msgtype)
        if key not in self._connections:
            self._connections[key] = self._writer.add_connection(topic, msgtype, typestore=TYPESTORE)
            self.counts[topic] = 0
        return self._connections[key]

    def write(self, topic: str, message, log_time: int) -> None:
        """Write a rosbags message (see :func:`from_rclpy` for rclpy ones) at ``log_time`` ns."""
        msgtype = message.__msgtype__
        self.write_raw(topic, msgtype, TYPESTORE.serialize_cdr(message, msgtype), log_time)

    def write_raw(self, topic: str, msgtype: str, data, log_time: int) -> None:
        """Write CDR bytes of a Jazzy message type as they are (e.g. copied from another bag)."""
        self._writer.write(self._connection(topic, msgtype), int(log_time), data)
        self.counts[topic] += 1


# -------------------------------------------------------------------- replay
#: Node name under which replays write the predictions (``<node>/mean`` ...).
NODE_NAMESPACE = "/promp_predictor"

#: Every topic the node publishes predictions on, relative to its name, and its type.
PREDICTION_TOPICS = {name: topic.type for name, topic in NODE_PREDICTION_TOPICS.items()}

INPUT_TYPE_OF = {JOINT_STATE: "joint_state", POINT_STAMPED: "point"}


@dataclass
class ReplayResult:
    """What a replay did.

    Attributes
    ----------
    out : Path
        The bag written.
    topic : str
        The observation topic replayed.
    samples : int
        Observation messages fed (offline) or published (live).
    written : dict of str to int
        Messages written per topic of ``out``.
    counts : dict of str to int
        The session's counts (offline): received, processed, published, idle, movements.
    drops : dict of str to int
        Dropped samples per reason (offline).
    movements_before_markers : int
        Of ``counts['movements']``, those started before the first ``start:``
        marker (offline, with a marker topic): in start_mode 'service' the
        session starts one at the first sample, the rest before the first marker.
    """

    out: Path
    topic: str
    samples: int
    written: dict
    counts: dict
    drops: dict
    movements_before_markers: int = 0


def check_topics(bag, topic: str | None, marker_topic: str | None) -> tuple[str, str]:
    """The observation topic to replay (default: the bag's only one) and its type; BagError naming a bad one."""
    types = topic_types(bag)
    topic = topic or observation_topic(bag)
    msgtype = _require_topic(bag, types, topic, OBSERVATION_TYPES)
    if marker_topic is not None:
        _require_topic(bag, types, marker_topic, (STRING,))
    return topic, msgtype


def _first_observation(bag, topic: str) -> Observation:
    for connection, log_time, _, message in raw_messages(bag, [topic]):
        return to_observation(connection.msgtype, message, log_time)
    raise BagError(f"{bag}: topic '{topic}' has no messages")


def _session_for(library: ProMPLibrary, bag, topic: str, msgtype: str, parameters: dict):
    """A PredictionSession configured like the node from ROS parameters, and the frame_id parameter.

    Without ``joint_names`` the session takes the library's DoF names when the
    bag's joints include them all (as the node does); without ``point_axes`` the
    library's DoF names when they are coordinates (``x``, ``y``, ``z``), else the
    node's ``xy``.
    """
    parameters = dict(parameters)
    parameters.pop("library_path", None)            # the library is given explicitly
    # The learning's parameters are its own (replay's observe callback, SessionLearning), not the session's.
    for name in (*LIVE_ONLY_PARAMETERS, "learning", *(spec.name for spec in LEARNING_PARAMETERS)):
        parameters.pop(name, None)
    frame_id = parameters.pop("frame_id", "world")
    if not isinstance(frame_id, str):
        raise BagError(f"parameter frame_id must be a string, got {frame_id!r}")
    input_type = parameters.pop("input_type", INPUT_TYPE_OF[msgtype])
    if input_type != INPUT_TYPE_OF[msgtype]:
        raise BagError(f"parameter input_type is {input_type!r} but topic '{topic}' is {msgtype}")
    try:
        joint_names = check_joint_names(parameters.pop("joint_names", None) or ())
    except ValueError as error:
        raise BagError(str(error)) from None
    point_axes = parameters.pop("point_axes", None)
    first = _first_observation(bag, topic)
    dofs = ", ".join(library.dof_names)
    if input_type == "joint_state":
        selected = joint_names or (library.dof_names if set(library.dof_names) <= set(first.names) else first.names)
        missing = [name for name in selected if name not in first.names]
        if missing or len(selected) != library.n_dofs:
            raise BagError(f"{bag}: topic '{topic}' has joints {', '.join(first.names) or 'none'}; the library "
                           f"has {library.n_dofs} DoFs ({dofs})" + (f", joint_names {list(joint_names)}"
                                                                    if joint_names else ""))
    elif library.n_dofs > len(POINT_AXES):
        raise BagError(f"{bag}: topic '{topic}' is a point (x, y, z); the library has {library.n_dofs} DoFs ({dofs})")
    elif point_axes is None:
        point_axes = "".join(library.dof_names) if set(library.dof_names) <= set(POINT_AXES) else "xy"
    try:
        session = PredictionSession(library, input_type=input_type, joint_names=joint_names,
                                    point_axes="xy" if point_axes is None else point_axes, **parameters)
    except ValueError as error:
        raise BagError(f"{bag}: {error}") from None
    return session, frame_id


class SessionReplay:
    """A bag's observations fed through a :class:`PredictionSession` as the node feeds its messages.

    Parameters
    ----------
    bag : path
    library : ProMPLibrary
    topic : str, optional
        JointState or PointStamped topic (default: the bag's only one).
    marker_topic : str, optional
        ``std_msgs/String`` movement markers; each ``start:`` one resets the
        session, as a call of the node's ``~/reset`` does.
    parameters : dict, optional
        The node's ROS parameters (``method``, ``start_mode``, ``joint_names``,
        ``point_axes``, ``frame_id``, ...); ``library_path`` is ignored.

    Attributes
    ----------
    session : PredictionSession
    frame_id : str
        The ``frame_id`` parameter.
    topic : str
    n_samples : int
        Messages on ``topic``.

    Iterating yields ``(connection, log_time, rawdata, message, outcome)`` for
    every observation and marker in log-time order; ``outcome`` is the
    session's :class:`~promp_predictor_ros.session.Outcome` of an
    observation and None for a marker.
    """

    def __init__(self, bag, library: ProMPLibrary, topic: str | None = None, marker_topic: str | None = None,
                 parameters: dict | None = None):
        self.bag = bag
        self.topic, msgtype = check_topics(bag, topic, marker_topic)
        self.marker_topic = marker_topic
        self.session, self.frame_id = _session_for(library, bag, self.topic, msgtype, parameters or {})
        with open_bag(bag) as reader:
            self.n_samples = reader.topics[self.topic].msgcount

    def __iter__(self) -> Iterator:
        topics = [t for t in (self.topic, self.marker_topic) if t]
        for connection, log_time, rawdata, message in raw_messages(self.bag, topics):
            if connection.topic == self.topic:
                yield connection, log_time, rawdata, message, self.session.step_message(message)
                continue
            if message.data.strip().startswith(MARKER_START):
                self.session.reset()
            yield connection, log_time, rawdata, message, None


def replay_offline(bag, library: ProMPLibrary, out, topic: str | None = None, marker_topic: str | None = None,
                   parameters: dict | None = None, node: str = NODE_NAMESPACE, overwrite: bool = False,
                   progress=None, observe=None) -> ReplayResult:
    """Run the node's logic over a bag and write every prediction as the node publishes it.

    Observations go through a :class:`SessionReplay`; every published
    outcome is written as :func:`prediction_messages` builds it for the node,
    on ``<node>/mean`` ..., at the observation's log time. The input and
    marker topics are copied.

    Parameters
    ----------
    bag, out : path
        Bag to read; bag to create (mcap).
    library : ProMPLibrary
    topic, marker_topic, parameters
        As for :class:`SessionReplay`.
    node : str
        Node name the prediction topics are written under.
    overwrite : bool
        Replace ``out`` if it is a bag.
    progress : callable, optional
        Called with ``(observations fed, observations in the bag)`` after every observation.
    observe : callable, optional
        Called with ``(session, message, outcome)`` after every observation and, with outcome None,
        after every marker (once a ``start:`` marker has reset the session).

    Returns
    -------
    ReplayResult
    """
    replay = SessionReplay(bag, library, topic, marker_topic, parameters)
    session = replay.session
    point_input = session.input_type == "point"
    samples = movements_before_markers = 0
    marked = marker_topic is None
    with BagWriter(out, overwrite=overwrite) as writer:
        for connection, log_time, rawdata, message, outcome in replay:
            writer.write_raw(connection.topic, connection.msgtype, rawdata, log_time)
            if outcome is None:
                marked = marked or message.data.strip().startswith(MARKER_START)
                if observe is not None:
                    observe(session, message, None)
                continue
            samples += 1
            movements_before_markers += outcome.started and not marked
            if outcome.publish:
                built = prediction_messages(session, outcome, message.header, replay.frame_id,
                                            message.point if point_input else None)
                for name, ros_message in built.items():
                    writer.write(f"{node}/{name}", from_rclpy(ros_message), log_time)
            if observe is not None:
                observe(session, message, outcome)
            if progress is not None:
                progress(samples, replay.n_samples)
    return ReplayResult(Path(out), replay.topic, samples, dict(writer.counts), dict(session.counts),
                        dict(session.drops), movements_before_markers)
