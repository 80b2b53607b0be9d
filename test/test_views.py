"""The ready views, config/predictor.rviz and config/foxglove_layout.json: valid, installed, naming node topics."""

import json
import re
import shutil
from distutils.core import run_setup
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from promp_predictor_ros import messages
from promp_predictor_ros.bagtools import read_observations
from promp_predictor_ros.cli_support import load_params_file
from promp_predictor_ros.core import ProMPLibrary
from promp_predictor_ros.node_interface import (
    DIAGNOSTICS_TOPIC,
    DIAGNOSTICS_TYPE,
    FULLY_QUALIFIED_NODE_NAME,
    PREDICTION_TOPICS,
    message_class,
    prediction_topic,
)

ROOT = Path(__file__).resolve().parent.parent
RVIZ = ROOT / "config/predictor.rviz"
FOXGLOVE = ROOT / "config/foxglove_layout.json"
ARM_BAG, ARM_TOPIC = ROOT / "bags/arm_test", "/joint_states"
ARM_LIBRARY = ProMPLibrary.load(ROOT / "config/arm_library.npz")
#: Every topic the node publishes, with its message type.
PUBLISHED = {prediction_topic(name): topic.type for name, topic in PREDICTION_TOPICS.items()} | {
    DIAGNOSTICS_TOPIC: DIAGNOSTICS_TYPE}
#: The message type each RViz display of the config shows (rviz_default_plugins' display classes).
RVIZ_DISPLAYS = {"rviz_default_plugins/MarkerArray": "visualization_msgs/msg/MarkerArray",
                 "rviz_default_plugins/Path": "nav_msgs/msg/Path"}
FOXGLOVE_PANELS = {"3D", "Plot", "DiagnosticSummary", "DiagnosticStatusPanel", "RawMessages"}


def rviz_displays() -> list[dict]:
    return yaml.safe_load(RVIZ.read_text())["Visualization Manager"]["Displays"]


def foxglove_layout() -> dict:
    return json.loads(FOXGLOVE.read_text())


def layout_panels(node) -> list[str]:
    """The panel ids of a Foxglove layout tree (a panel id, or a split of two subtrees)."""
    if isinstance(node, str):
        return [node]
    assert set(node) <= {"first", "second", "direction", "splitPercentage"}
    assert node["direction"] in ("row", "column")
    return layout_panels(node["first"]) + layout_panels(node["second"])


def message_path(path: str) -> tuple[str, str]:
    """Topic and field path of a Foxglove message path: ``/a/b.data[-7]`` is ``/a/b`` and ``data[-7]``."""
    topic, _, fields = path.partition(".")
    return topic, fields


def resolve(message, fields: str):
    """What ``fields`` (``name[index]`` steps joined by dots; negative indices from the end) picks from ``message``."""
    value = message
    for step in fields.split("."):
        name, index = re.fullmatch(r"(\w+)(?:\[(-?\d+)\])?", step).groups()
        value = getattr(value, name)
        if index is not None:
            value = value[int(index)]
    return value


def marker_namespaces() -> set[str]:
    """The namespaces of the node's markers, joint and point input, from the node's own message builders."""
    prediction = SimpleNamespace(phase=np.linspace(0, 1, 5), time=np.linspace(0, 2, 5), duration=2.0,
                                 mean=np.zeros((5, 2)))                                  # what the builders read
    header = messages.Header(frame_id="world")
    lower, upper = prediction.mean - 1, prediction.mean + 1
    joints = messages.joint_markers(prediction, lower, upper, header, ("a", "b"), lane_spacing=1.0, width=0.01)
    points = messages.point_markers(prediction, lower, upper, header, "xy", (0, 0, 0), width=0.01)
    return {marker.ns for marker in joints.markers + points.markers}


# ------------------------------------------------------------------------------------------------ RViz
def test_rviz_config_is_an_rviz2_config_in_the_params_files_frame():
    config = yaml.safe_load(RVIZ.read_text())
    assert {"Panels", "Visualization Manager", "Window Geometry"} <= set(config)
    assert all(panel["Class"].startswith("rviz_common/") for panel in config["Panels"])
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == load_params_file(ROOT / "config/predictor.yaml")["frame_id"]
    assert manager["Views"]["Current"]["Class"].startswith("rviz_default_plugins/")
    assert {display["Class"] for display in manager["Displays"]} <= {"rviz_default_plugins/Grid", *RVIZ_DISPLAYS}


def test_rviz_shows_every_topic_of_the_node_it_has_a_display_for_and_no_other():
    shown = {display["Topic"]["Value"]: RVIZ_DISPLAYS[display["Class"]]
             for display in rviz_displays() if display["Class"] in RVIZ_DISPLAYS}
    displayable = {topic: kind for topic, kind in PUBLISHED.items() if kind in RVIZ_DISPLAYS.values()}
    assert shown == displayable
    assert all(display["Enabled"] and display["Topic"]["Reliability Policy"] == "Reliable"
               for display in rviz_displays() if display["Class"] in RVIZ_DISPLAYS)


def test_rviz_lists_the_namespaces_of_the_nodes_markers():
    (markers,) = (d for d in rviz_displays() if d["Class"] == "rviz_default_plugins/MarkerArray")
    assert markers["Namespaces"] == dict.fromkeys(marker_namespaces(), True)


# ------------------------------------------------------------------------------------------------ Foxglove
def test_foxglove_layout_has_the_structure_foxglove_loads():
    layout = foxglove_layout()
    assert set(layout) == {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}
    panels = layout_panels(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])           # each panel once, each config in the layout
    assert {panel.split("!")[0] for panel in panels} == FOXGLOVE_PANELS
    assert all(re.fullmatch(r"[A-Za-z0-9 ]+![A-Za-z0-9_]+", panel) for panel in panels)


def test_every_foxglove_path_names_a_field_of_a_topic_the_node_publishes_or_the_live_input():
    layout = foxglove_layout()["configById"]
    input_message = message_class("sensor_msgs/msg/JointState")(name=["j"] * 7, position=[0.0] * 7)
    paths = [path["value"] for panel, config in layout.items() if panel.startswith("Plot!") for path in config["paths"]]
    assert paths
    for path in paths:
        topic, fields = message_path(path)
        if topic == ARM_TOPIC:
            assert isinstance(resolve(input_message, fields), float)
        else:
            kind = PUBLISHED[topic]
            assert kind == "std_msgs/msg/Float64MultiArray", path
            assert isinstance(resolve(message_class(kind)(data=[0.0] * 7), fields), float)
    three_d = next(config for panel, config in layout.items() if panel.startswith("3D!"))
    assert set(three_d["topics"]) == {t for t, kind in PUBLISHED.items() if kind in RVIZ_DISPLAYS.values()}
    assert three_d["followTf"] == load_params_file(ROOT / "config/predictor.yaml")["frame_id"]
    raw = [config["topicPath"] for panel, config in layout.items() if panel.startswith("RawMessages!")]
    assert raw and all(message_path(path)[0] in PUBLISHED for path in raw)


def test_foxglove_diagnostics_panels_show_the_nodes_diagnostics():
    layout = foxglove_layout()["configById"]
    summary = next(config for panel, config in layout.items() if panel.startswith("DiagnosticSummary!"))
    detail = next(config for panel, config in layout.items() if panel.startswith("DiagnosticStatusPanel!"))
    assert summary["topicToRender"] == detail["topicToRender"] == DIAGNOSTICS_TOPIC
    assert detail["selectedHardwareId"] == FULLY_QUALIFIED_NODE_NAME          # the node's DiagnosticStatus.hardware_id


def test_foxglove_plots_each_arm_joint_input_against_the_band_and_mean_of_that_joint():
    """Plot j draws input joint j and the mean, lower and upper of DoF j at the end of the predicted movement."""
    layout = foxglove_layout()["configById"]
    names = ARM_LIBRARY.dof_names
    assert read_observations(ARM_BAG, ARM_TOPIC)[0].names[:len(names)] == names    # position[j] is joint j
    horizon = 100
    arrays = {name: np.arange(horizon * len(names), dtype=float).reshape(horizon, len(names)) + 1000 * k
              for k, name in enumerate(("mean", "lower", "upper"))}
    sent = {prediction_topic(name): messages.multi_array(values, ("time", "dof")) for name, values in arrays.items()}
    plotted = set()
    for panel, config in layout.items():
        if not panel.startswith("Plot!"):
            continue
        (joint,) = (j for j, name in enumerate(names) if name in config["foxglovePanelTitle"].split(":")[0].split())
        plotted.add(joint)
        topics = {}
        for path in config["paths"]:
            topic, fields = message_path(path["value"])
            topics[topic] = fields
            if topic == ARM_TOPIC:
                assert fields == f"position[{joint}]"
            else:
                name = topic.rsplit("/", 1)[1]
                assert resolve(sent[topic], fields) == arrays[name][-1, joint]
        assert set(topics) == {ARM_TOPIC, *sent}
    assert plotted == set(range(len(names)))


# ------------------------------------------------------------------------------------------------ install
def test_setup_installs_both_views_into_the_share_config_folder(monkeypatch, tmp_path):
    monkeypatch.chdir(ROOT)                               # setup.py globs relative to the checkout
    distribution = run_setup(str(ROOT / "setup.py"), stop_after="init")
    for folder, files in distribution.data_files:
        (tmp_path / folder).mkdir(parents=True, exist_ok=True)
        for name in files:
            shutil.copy(ROOT / name, tmp_path / folder)
    config = tmp_path / "share/promp_predictor_ros/config"
    assert (config / RVIZ.name).read_bytes() == RVIZ.read_bytes()
    assert (config / FOXGLOVE.name).read_bytes() == FOXGLOVE.read_bytes()


@pytest.mark.parametrize("view", [RVIZ, FOXGLOVE], ids=lambda p: p.name)
def test_the_views_name_the_node_only_by_its_topics(view):
    """No view names a topic of the node that it does not publish (e.g. a renamed or removed one)."""
    named = set(re.findall(r"/promp_predictor/[A-Za-z_]+", view.read_text()))
    assert named and named <= set(PUBLISHED)
