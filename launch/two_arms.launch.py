"""Two promp_predictor nodes, one per arm, each in its own namespace: /left_arm/promp_predictor listening on
/left_arm/joint_states and /right_arm/promp_predictor on /right_arm/joint_states, from one params file.

    ros2 launch promp_predictor_ros two_arms.launch.py left_library:=/path/to/left.npz \
        right_library:=/path/to/right.npz right_input_topic:=/right/joint_states

``ros2 launch promp_predictor_ros two_arms.launch.py --show-args`` lists the arguments; what it starts is
:func:`promp_predictor_ros.launch_description.two_arms_nodes` (plain data, tested there).
"""

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from promp_predictor_ros.launch_description import PACKAGE, TWO_ARMS_ARGUMENTS, two_arms_nodes


def _nodes(context):
    values = {argument.name: LaunchConfiguration(argument.name).perform(context) for argument in TWO_ARMS_ARGUMENTS}
    return [Node(**node.node_arguments()) for node in two_arms_nodes(get_package_share_directory(PACKAGE), **values)]


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(argument.name, default_value=argument.default,
                                                    description=argument.description)
                              for argument in TWO_ARMS_ARGUMENTS] + [OpaqueFunction(function=_nodes)])
