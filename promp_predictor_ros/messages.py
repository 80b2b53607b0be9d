"""ROS messages of a prediction: what the node publishes and the offline replay records.

Every builder is a pure function of a core prediction in time
(:class:`~promp_predictor_ros.core.timing.TimedPrediction`) and a header;
:func:`prediction_messages` assembles all topics of one published sample
from a :class:`~promp_predictor_ros.session.PredictionSession` and its :class:`~promp_predictor_ros.session.Outcome`.

Array layouts (``std_msgs/Float64MultiArray``, data row-major, ``data_offset`` 0,
strides as ``std_msgs/MultiArrayLayout`` defines them: ``dim[i].stride`` is the
product of the sizes of dimensions i and after):

=================  ==========================================  =====================================
topic              dim[0]                                      dim[1]
=================  ==========================================  =====================================
``mean``           ``time`` T, stride T*D                      ``dof`` D, stride D
``lower/upper``    as ``mean``: mean -/+ band_sigma * std
``variance``       as ``mean``
``phase``          ``time`` T, stride T: the horizon's phases
``coefficients``   ``primitive`` N, stride N*(1+2D)            ``coefficient`` 1+2D, stride 1+2D
``timing``         ``timing`` 5, stride 5: ``TIMING_FIELDS``
=================  ==========================================  =====================================

A row of ``coefficients`` is ``[contribution, scale_1 .. scale_D, shift_1 .. shift_D]``
of one primitive (d_n, u_n, v_n of Eqs. 8 and 12), primitives in library
order. ``timing`` holds :data:`~promp_predictor_ros.node_interface.TIMING_FIELDS`
in that order. Times in the stamped messages (``time_from_start``, the path's
stamps, the markers' x) are the prediction's own (``prediction.time``: with
``duration`` 0 on the movement's estimated duration). ``Float64MultiArray`` has no header: the arrays of one sample are
published together, right before the stamped trajectory/path and markers.
"""

from __future__ import annotations

import array
import functools

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Path
from std_msgs.msg import ColorRGBA, Float64MultiArray, Header, MultiArrayDimension, MultiArrayLayout
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from .node_interface import PREDICTION_TOPICS, TIMING_FIELDS, InputType

MEAN_COLOR = ColorRGBA(r=0.12, g=0.47, b=0.71, a=1.0)
BAND_COLOR = ColorRGBA(r=0.12, g=0.47, b=0.71, a=0.35)
TEXT_COLOR = ColorRGBA(r=0.9, g=0.9, b=0.9, a=1.0)


#: The range of ``builtin_interfaces/Time.sec`` (int32).
TIME_SEC_RANGE = (-2**31, 2**31 - 1)


def time_message(seconds: float) -> Time:
    """Float seconds as ``builtin_interfaces/Time`` (nanoseconds rounded), saturated at the range of its
    ``sec`` (a movement that starts near the end of it has poses stamped beyond)."""
    sec, nanosec = divmod(round(seconds * 1e9), 1_000_000_000)
    if sec > TIME_SEC_RANGE[1]:
        return Time(sec=TIME_SEC_RANGE[1], nanosec=999_999_999)
    if sec < TIME_SEC_RANGE[0]:
        return Time(sec=TIME_SEC_RANGE[0], nanosec=0)
    return Time(sec=sec, nanosec=nanosec)


def duration_message(seconds: float) -> Duration:
    """Non-negative float seconds as ``builtin_interfaces/Duration``."""
    nanoseconds = round(seconds * 1e9)
    return Duration(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


@functools.lru_cache(maxsize=64)
def _layout(shape: tuple, labels: tuple) -> MultiArrayLayout:
    """The row-major layout of ``shape``, built once per shape: messages share it (nothing mutates it)."""
    strides = np.cumprod(shape[::-1])[::-1]
    return MultiArrayLayout(dim=[MultiArrayDimension(label=label, size=int(size), stride=int(stride))
                                 for label, size, stride in zip(labels, shape, strides)], data_offset=0)


def multi_array(values: np.ndarray, labels) -> Float64MultiArray:
    """``values`` as a Float64MultiArray, one labelled dimension per axis, row-major."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    if values.ndim != len(labels):
        raise ValueError(f"{values.ndim}-D values need {values.ndim} labels, got {list(labels)}")
    data = array.array("d")
    data.frombytes(values.tobytes())
    return Float64MultiArray(layout=_layout(values.shape, tuple(labels)), data=data)


def coefficients_array(prediction) -> Float64MultiArray:
    """Per primitive ``[contribution, scale (D), shift (D)]``, layout ``primitive`` x ``coefficient``."""
    table = np.hstack([prediction.contributions[:, None], prediction.scale, prediction.shift])
    return multi_array(table, ("primitive", "coefficient"))


def timing_array(prediction) -> Float64MultiArray:
    """``TIMING_FIELDS`` of a prediction in time, layout ``timing``."""
    remaining = max(prediction.duration - prediction.observed_time, 0.0)
    values = dict(phase=prediction.observed_phase, speed=prediction.speed, duration=prediction.duration,
                  duration_std=prediction.duration_std, remaining=remaining)
    return multi_array(np.array([values[name] for name in TIMING_FIELDS]), ("timing",))


def joint_trajectory(prediction, header: Header, joint_names) -> JointTrajectory:
    """The predicted mean from the last observation on, as a JointTrajectory.

    Its points are the horizon phases after the observed one;
    ``time_from_start`` counts from ``header.stamp`` (the observation):
    ``prediction.time - prediction.observed_time``. Once the movement has
    passed phase 1 the trajectory has no points.
    """
    ahead = prediction.phase > prediction.observed_phase
    offsets = prediction.time[ahead] - prediction.observed_time
    points = [JointTrajectoryPoint(positions=array.array("d", row.tobytes()), time_from_start=duration_message(t))
              for row, t in zip(prediction.mean[ahead], offsets.tolist())]
    return JointTrajectory(header=header, joint_names=list(joint_names), points=points)


def points_3d(values: np.ndarray, axes: str, fill) -> np.ndarray:
    """(T, 3) points with the coordinates ``axes`` from ``values`` (T, len(axes)), the others from ``fill``."""
    points = np.tile(np.asarray(fill, dtype=float), (len(values), 1))
    points[:, ["xyz".index(axis) for axis in axes]] = values
    return points


def path(prediction, header: Header, axes: str, fill, movement_start: float) -> Path:
    """The predicted mean of a point as a nav_msgs/Path over the whole movement.

    Each pose is stamped ``movement_start + prediction.time``; coordinates not
    in ``axes`` are taken from ``fill`` (the observed point); orientations are
    the identity.
    """
    poses = []
    for (x, y, z), time in zip(points_3d(prediction.mean, axes, fill).tolist(), prediction.time.tolist()):
        pose = PoseStamped(header=Header(stamp=time_message(movement_start + time),
                                         frame_id=header.frame_id))
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, z
        pose.pose.orientation.w = 1.0
        poses.append(pose)
    return Path(header=header, poses=poses)


def _points(xyz: np.ndarray) -> list:
    return [Point(x=x, y=y, z=z) for x, y, z in xyz.tolist()]


def _marker(header: Header, namespace: str, index: int, kind: int, width: float, color: ColorRGBA) -> Marker:
    marker = Marker(header=header, ns=namespace, id=index, type=kind, action=Marker.ADD, color=color)
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = marker.scale.z = width
    return marker


def point_markers(prediction, lower, upper, header: Header, axes: str, fill, width: float) -> MarkerArray:
    """Mean (LINE_STRIP, ns ``mean``) and band (LINE_LIST error bars along each axis, ns ``band``) in space."""
    mean = points_3d(prediction.mean, axes, fill)
    bars = []
    for column, axis in enumerate(axes):
        low, high = mean.copy(), mean.copy()
        low[:, "xyz".index(axis)], high[:, "xyz".index(axis)] = lower[:, column], upper[:, column]
        bars.append(np.stack([low, high], axis=1).reshape(-1, 3))
    mean_marker = _marker(header, "mean", 0, Marker.LINE_STRIP, width, MEAN_COLOR)
    mean_marker.points = _points(mean)
    band_marker = _marker(header, "band", 0, Marker.LINE_LIST, 0.5 * width, BAND_COLOR)
    band_marker.points = _points(np.concatenate(bars))
    return MarkerArray(markers=[mean_marker, band_marker])


def joint_markers(prediction, lower, upper, header: Header, joint_names, lane_spacing: float,
                  width: float) -> MarkerArray:
    """A strip chart in the x-y plane: x is time since the movement start (s, ``prediction.time``), y the joint value.

    Joint j is drawn in lane ``y + j * lane_spacing``: its mean as a LINE_STRIP
    (ns ``mean``, id j), its band as a LINE_LIST of vertical bars from lower to
    upper at every horizon phase (ns ``band``, id j) and its name as text
    (ns ``label``, id j) at the lane's start.
    """
    time = prediction.time
    zeros = np.zeros_like(time)
    markers = []
    for j, name in enumerate(joint_names):
        offset = j * lane_spacing
        mean_marker = _marker(header, "mean", j, Marker.LINE_STRIP, width, MEAN_COLOR)
        mean_marker.points = _points(np.c_[time, prediction.mean[:, j] + offset, zeros])
        bars = np.stack([np.c_[time, lower[:, j] + offset, zeros], np.c_[time, upper[:, j] + offset, zeros]], axis=1)
        band_marker = _marker(header, "band", j, Marker.LINE_LIST, 0.5 * width, BAND_COLOR)
        band_marker.points = _points(bars.reshape(-1, 3))
        label = _marker(header, "label", j, Marker.TEXT_VIEW_FACING, 2.0 * width + 0.3 * lane_spacing, TEXT_COLOR)
        label.text = name
        label.pose.position.x, label.pose.position.y = -0.05 * prediction.duration, offset
        markers += [mean_marker, band_marker, label]
    return MarkerArray(markers=markers)


def prediction_messages(session, outcome, header, frame_id: str = "world", point=None, topics=None) -> dict:
    """All messages of one published sample, keyed by their prediction topic (``node_interface.PREDICTION_TOPICS``).

    Parameters
    ----------
    session : PredictionSession
    outcome : Outcome
        A published outcome of ``session``.
    header : std_msgs/Header-like
        The input's header (``stamp.sec``, ``stamp.nanosec``, ``frame_id``);
        every stamped message carries its stamp.
    frame_id : str
        Frame of the path and markers when the input header has none.
    point : geometry_msgs/Point-like, optional
        The observed point (point input): coordinates not in ``point_axes``
        are drawn at its values.
    topics : collection of str, optional
        Build only these (e.g. those with subscribers); default all.

    Returns
    -------
    dict
        ``mean``, ``lower``, ``upper``, ``variance``, ``phase``,
        ``coefficients`` and ``timing`` always; with ``outcome.display`` also ``trajectory``
        (joint input) or ``path`` (point input), and ``markers``.
    """
    prediction = outcome.prediction
    lower, upper = session.band(prediction)
    wanted = PREDICTION_TOPICS if topics is None else topics
    arrays = {
        "mean": lambda: multi_array(prediction.mean, ("time", "dof")),
        "lower": lambda: multi_array(lower, ("time", "dof")),
        "upper": lambda: multi_array(upper, ("time", "dof")),
        "variance": lambda: multi_array(prediction.variance, ("time", "dof")),
        "phase": lambda: multi_array(prediction.phase, ("time",)),
        "coefficients": lambda: coefficients_array(prediction),
        "timing": lambda: timing_array(prediction),
    }
    messages = {name: build() for name, build in arrays.items() if name in wanted}
    if not outcome.display:
        return messages
    stamped = Header(stamp=Time(sec=header.stamp.sec, nanosec=header.stamp.nanosec),
                     frame_id=header.frame_id or frame_id)
    scale = session.data_scale
    width = 0.01 * scale
    if session.input_type == InputType.JOINT_STATE:
        names = session.joint_names or session.library.dof_names
        if "trajectory" in wanted:
            messages["trajectory"] = joint_trajectory(prediction, stamped, names)
        if "markers" in wanted:
            messages["markers"] = joint_markers(prediction, lower, upper, stamped, names, lane_spacing=1.5 * scale,
                                                width=width)
    else:
        fill = (0.0, 0.0, 0.0) if point is None else (point.x, point.y, point.z)
        if "path" in wanted:
            messages["path"] = path(prediction, stamped, session.point_axes, fill, session.movement_start)
        if "markers" in wanted:
            messages["markers"] = point_markers(prediction, lower, upper, stamped, session.point_axes, fill, width)
    return messages
