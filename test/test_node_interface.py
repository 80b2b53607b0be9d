"""The node's ROS interface as data: importable without ROS, and its type names resolve to ROS types."""

import subprocess
import sys

import pytest

from promp_predictor_ros.node_interface import (
    ARRAY_TOPICS,
    DIAGNOSTICS_TYPE,
    FULLY_QUALIFIED_NODE_NAME,
    INPUT_MESSAGE_TYPES,
    NODE_NAME,
    PREDICTION_TOPICS,
    SERVICES,
    InputType,
    message_class,
    prediction_topic,
    prediction_topics,
)

#: Modules the interface, the session and the messages' data must do without.
ROS_MODULES = ("rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "nav_msgs", "trajectory_msgs",
               "visualization_msgs", "diagnostic_msgs", "std_srvs")


def test_the_interface_and_the_session_import_without_ros():
    blocked = "; ".join(f"sys.modules[{name!r}] = None" for name in ROS_MODULES)
    code = (f"import sys; {blocked}; "
            "import promp_predictor_ros.node_interface as interface, promp_predictor_ros.session as session; "
            "print(interface.NODE_NAME, session.PredictionSession.__name__)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == [NODE_NAME, "PredictionSession"]


@pytest.mark.parametrize("type_name", sorted({*(t.type for t in PREDICTION_TOPICS.values()),
                                              *INPUT_MESSAGE_TYPES.values(), DIAGNOSTICS_TYPE, *SERVICES.values()}))
def test_every_type_name_is_the_ros_type_of_its_class(type_name):
    cls = message_class(type_name)
    package, kind, name = type_name.split("/")
    assert (cls.__module__.split(".")[:2], cls.__name__) == ([package, kind], name)


def test_each_input_type_has_its_stamped_prediction_topic():
    assert set(prediction_topics(InputType.JOINT_STATE)) == {*ARRAY_TOPICS, "trajectory", "markers"}
    assert set(prediction_topics("point")) == {*ARRAY_TOPICS, "path", "markers"}
    assert ARRAY_TOPICS == ("mean", "lower", "upper", "variance", "phase", "coefficients", "timing")
    assert set(INPUT_MESSAGE_TYPES) == set(InputType)


def test_prediction_topic_names():
    assert prediction_topic("mean") == f"{FULLY_QUALIFIED_NODE_NAME}/mean" == "/promp_predictor/mean"
    assert prediction_topic("path", node="/robot/predictor") == "/robot/predictor/path"
