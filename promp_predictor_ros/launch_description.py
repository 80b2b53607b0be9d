"""What the launch files start, as plain data: each predictor node's package, executable, name, namespace,
parameters and remappings, and the launch arguments that set them.

``launch/predictor.launch.py`` (one node) and ``launch/two_arms.launch.py`` (two, one per namespace) only
turn these descriptions into ``launch_ros.actions.Node`` objects (``Node(**description.node_arguments())``),
so what they start is tested here without ``launch`` installed. Nothing here imports rclpy or launch.

A node reads the params file first and the overrides after it, so an argument given on the
``ros2 launch`` command line wins over the file; an empty argument leaves the file's value. The params file
must be keyed ``/**:`` (or by the node's namespaced name) to apply to a node in a namespace.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .node_interface import INPUT_TOPIC, NODE_NAME
from .package_share import PACKAGE

#: The node's executable (``setup.py``'s console script, ``ros2 run promp_predictor_ros predictor_node``).
EXECUTABLE = "predictor_node"
#: The params file of the package, relative to its share directory.
PARAMS_FILE = Path("config") / "predictor.yaml"


@dataclass(frozen=True)
class LaunchArgument:
    """One ``ros2 launch ... NAME:=VALUE`` argument: its name, default and description."""

    name: str
    default: str
    description: str


@dataclass(frozen=True)
class NodeDescription:
    """One node to start, as ``launch_ros.actions.Node`` takes it.

    Attributes
    ----------
    package, executable, name, namespace : str
    params_file : Path
        Read first.
    overrides : dict of str to str
        Parameters set after the file (``library_path``, ``input_type``).
    remappings : tuple of (str, str)
        ``(from, to)``: the input topic to the source's topic.
    """

    package: str
    executable: str
    name: str
    namespace: str
    params_file: Path
    overrides: dict
    remappings: tuple

    def node_arguments(self) -> dict:
        """Keyword arguments of ``launch_ros.actions.Node``."""
        parameters = [str(self.params_file)] + ([dict(self.overrides)] if self.overrides else [])
        return {"package": self.package, "executable": self.executable, "name": self.name,
                "namespace": self.namespace, "parameters": parameters, "remappings": list(self.remappings),
                "output": "screen"}


#: Arguments of ``predictor.launch.py``.
PREDICTOR_ARGUMENTS = (
    LaunchArgument("namespace", "", "namespace of the node (empty: the root namespace)"),
    LaunchArgument("input_topic", "/joint_states",
                   "topic the node predicts from (its 'observations' remapped; relative names are in the "
                   "namespace)"),
    LaunchArgument("library", "", "library file, as the node's library_path (empty: the params file's)"),
    LaunchArgument("input_type", "", "joint_state or point (empty: the params file's)"),
    LaunchArgument("params_file", "", "node parameters (empty: the installed config/predictor.yaml)"),
)

#: Arguments of ``two_arms.launch.py``: a namespace, input topic and library per arm, one params file.
TWO_ARMS_ARGUMENTS = tuple(
    LaunchArgument(f"{arm}_{name}", default, f"{arm} arm: {description}")
    for arm in ("left", "right")
    for name, default, description in (
        ("namespace", f"{arm}_arm", "namespace of its node"),
        ("input_topic", "joint_states", "topic its node predicts from (relative: in its namespace)"),
        ("library", "", "library file (empty: the params file's library_path)")))
TWO_ARMS_ARGUMENTS += (
    LaunchArgument("input_type", "", "joint_state or point for both (empty: the params file's)"),
    LaunchArgument("params_file", "", "parameters of both nodes (empty: the installed config/predictor.yaml)"),
)


def _values(arguments: dict, known: tuple) -> dict:
    """The launch arguments' values: ``known``'s defaults updated by ``arguments`` (ValueError naming unknown ones)."""
    values = {argument.name: argument.default for argument in known}
    unknown = sorted(set(arguments) - set(values))
    if unknown:
        raise ValueError(f"unknown launch argument(s) {', '.join(unknown)} (known: {', '.join(values)})")
    return {**values, **arguments}


def _node(share_directory, namespace: str, input_topic: str, library: str, input_type: str,
          params_file: str) -> NodeDescription:
    """One predictor node; empty ``library``, ``input_type`` and ``params_file`` are left to the params file."""
    path = Path(params_file) if params_file else Path(share_directory) / PARAMS_FILE
    if not path.is_file():
        raise ValueError(f"params file {path} does not exist"
                         + ("" if params_file else " (is promp_predictor_ros installed with colcon?)"))
    overrides = {name: value for name, value in (("library_path", library), ("input_type", input_type)) if value}
    return NodeDescription(package=PACKAGE, executable=EXECUTABLE, name=NODE_NAME, namespace=namespace,
                           params_file=path, overrides=overrides,
                           remappings=((INPUT_TOPIC, input_topic),) if input_topic else ())


def predictor_nodes(share_directory, **arguments: str) -> list:
    """The node ``predictor.launch.py`` starts, from :data:`PREDICTOR_ARGUMENTS`.

    Parameters
    ----------
    share_directory : path
        The package's installed share directory (the launch file passes
        ``get_package_share_directory('promp_predictor_ros')``); the default params file is in it.
    **arguments : str
        Launch arguments by name; the others take their defaults.

    Returns
    -------
    list of NodeDescription
        One.
    """
    values = _values(arguments, PREDICTOR_ARGUMENTS)
    return [_node(share_directory, **values)]


def two_arms_nodes(share_directory, **arguments: str) -> list:
    """The two nodes ``two_arms.launch.py`` starts, left and right, from :data:`TWO_ARMS_ARGUMENTS`
    (``share_directory`` as for :func:`predictor_nodes`)."""
    values = _values(arguments, TWO_ARMS_ARGUMENTS)
    nodes = [_node(share_directory, namespace=values[f"{arm}_namespace"], input_topic=values[f"{arm}_input_topic"],
                   library=values[f"{arm}_library"], input_type=values["input_type"],
                   params_file=values["params_file"])
             for arm in ("left", "right")]
    if nodes[0].namespace == nodes[1].namespace:
        raise ValueError(f"left_namespace and right_namespace are both {nodes[0].namespace!r}: two nodes of one "
                         "name in one namespace")
    return nodes
