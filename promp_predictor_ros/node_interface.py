"""The promp_predictor node's ROS interface: its name, input, output topics, services and their types.

Plain data, importable without rclpy: message types are ``package/msg/Name``
strings, so the bag tools, which read and write the node's topics without ROS,
name them from here as the node does. :func:`message_class` turns such a
string into the ROS message class where ROS is installed.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from enum import StrEnum

NODE_NAME = "promp_predictor"
#: The node's name with its namespace when it runs in the root namespace (``ros2 run``).
FULLY_QUALIFIED_NODE_NAME = f"/{NODE_NAME}"

#: The topic the node takes its samples from, relative to the node's namespace (remap it).
INPUT_TOPIC = "observations"


class InputType(StrEnum):
    """What the node's ``input_type`` parameter says the input topic carries."""

    JOINT_STATE = "joint_state"
    POINT = "point"


#: The message type of the input topic for each input type.
INPUT_MESSAGE_TYPES = {
    InputType.JOINT_STATE: "sensor_msgs/msg/JointState",
    InputType.POINT: "geometry_msgs/msg/PointStamped",
}

FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"


@dataclass(frozen=True)
class Topic:
    """One topic the node publishes a prediction on: message type, what it holds, for which input."""

    type: str
    description: str
    #: The input type the node publishes it for (None: for every input type).
    input_type: InputType | None = None


#: What ``~/timing`` holds, in this order (dim ``timing``): the phase the last sample was given, the speed
#: relative to the library's primitives (1: as demonstrated), the movement's estimated total duration (s) and
#: its standard deviation (s; 0 when ``duration`` fixes it), and the time from the last sample to the
#: estimated end (s; 0 past it).
TIMING_FIELDS = ("phase", "speed", "duration", "duration_std", "remaining")

#: The topics of a prediction, relative to the node's name (``~/mean`` ...), in the order they are sent.
PREDICTION_TOPICS = {
    "mean": Topic(FLOAT64_MULTI_ARRAY, "the predicted mean, dims time x dof"),
    "lower": Topic(FLOAT64_MULTI_ARRAY, "mean - band_sigma * std, dims time x dof"),
    "upper": Topic(FLOAT64_MULTI_ARRAY, "mean + band_sigma * std, dims time x dof"),
    "variance": Topic(FLOAT64_MULTI_ARRAY, "the predicted variance, dims time x dof"),
    "phase": Topic(FLOAT64_MULTI_ARRAY, "the horizon's phases"),
    "coefficients": Topic(FLOAT64_MULTI_ARRAY, "primitive x [contribution, scale(D), shift(D)]"),
    "timing": Topic(FLOAT64_MULTI_ARRAY, f"[{', '.join(TIMING_FIELDS)}] of the movement, dim timing"),
    "trajectory": Topic("trajectory_msgs/msg/JointTrajectory", "the mean ahead of the last sample",
                        InputType.JOINT_STATE),
    "path": Topic("nav_msgs/msg/Path", "the mean over the whole movement", InputType.POINT),
    "markers": Topic("visualization_msgs/msg/MarkerArray", "mean and band for RViz"),
}

#: The prediction topics that carry a Float64MultiArray, sent with every published prediction (the others
#: at most ``display_rate`` times a second).
ARRAY_TOPICS = tuple(name for name, topic in PREDICTION_TOPICS.items() if topic.type == FLOAT64_MULTI_ARRAY)

DIAGNOSTICS_TOPIC = "/diagnostics"
DIAGNOSTICS_TYPE = "diagnostic_msgs/msg/DiagnosticArray"

#: The node's services, relative to its name (``~/reset`` ...), and their type.
SERVICES = {
    "reset": "std_srvs/srv/Trigger",
    "reload_library": "std_srvs/srv/Trigger",
}

#: The learning's services (issue 14, :mod:`~promp_predictor_ros.node_learning`) and their type.
LEARNING_SERVICES = {
    "learn_last": "std_srvs/srv/Trigger",
    "save_library": "std_srvs/srv/Trigger",
}
#: The topic of the learning's decisions, relative to the node's name, and what it carries.
LEARNING_TOPIC_NAME = "learning"
LEARNING_TOPIC = Topic("std_msgs/msg/String", "the learning's decision at each end of a movement, as JSON")

#: Parameters only the live node uses, not what it predicts: how it takes its samples, where its
#: ~/save_library service writes (offline: ``replay --save-library``). An offline replay of a params
#: file leaves them out.
LIVE_ONLY_PARAMETERS = ("input_thread", "save_path")


def prediction_topics(input_type: InputType | str) -> dict[str, Topic]:
    """The prediction topics the node publishes for ``input_type``."""
    return {name: topic for name, topic in PREDICTION_TOPICS.items()
            if topic.input_type is None or topic.input_type == input_type}


def prediction_topic(name: str, node: str = FULLY_QUALIFIED_NODE_NAME) -> str:
    """The full name of the prediction topic ``name`` of the node named ``node`` (e.g. ``/promp_predictor/mean``)."""
    return f"{node}/{name}"


def message_class(type_name: str):
    """The ROS class of a ``package/msg/Name`` or ``package/srv/Name`` type (needs the ROS message packages)."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)
