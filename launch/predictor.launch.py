"""One promp_predictor node from a params file.

    ros2 launch promp_predictor_ros predictor.launch.py namespace:=left_arm input_topic:=/left/joint_states \
        library:=/path/to/arm.npz input_type:=joint_state

``ros2 launch promp_predictor_ros predictor.launch.py --show-args`` lists the arguments; what it starts is
:func:`promp_predictor_ros.launch_description.predictor_nodes` (plain data, tested there).
"""

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from promp_predictor_ros.launch_description import PACKAGE, PREDICTOR_ARGUMENTS, predictor_nodes


def _nodes(context):
    values = {argument.name: LaunchConfiguration(argument.name).perform(context) for argument in PREDICTOR_ARGUMENTS}
    return [Node(**node.node_arguments()) for node in predictor_nodes(get_package_share_directory(PACKAGE), **values)]


def generate_launch_description():
    return LaunchDescription([DeclareLaunchArgument(argument.name, default_value=argument.default,
                                                    description=argument.description)
                              for argument in PREDICTOR_ARGUMENTS] + [OpaqueFunction(function=_nodes)])
