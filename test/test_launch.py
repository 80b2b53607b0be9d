"""The launch files' node descriptions, the installed share directory they read, and how files are found in it."""

import ast
import shutil
import subprocess
import sys
from distutils.core import run_setup
from pathlib import Path

import pytest

from promp_predictor_ros import launch_description, package_share
from promp_predictor_ros.launch_description import (
    PREDICTOR_ARGUMENTS,
    TWO_ARMS_ARGUMENTS,
    predictor_nodes,
    two_arms_nodes,
)
from promp_predictor_ros.node import NODE_NAME

ROOT = Path(__file__).resolve().parent.parent
#: Each launch file and the description it is a thin call of.
LAUNCH_FILES = {"predictor.launch.py": ("PREDICTOR_ARGUMENTS", "predictor_nodes"),
                "two_arms.launch.py": ("TWO_ARMS_ARGUMENTS", "two_arms_nodes")}


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """An install prefix laid out as colcon installs the package: ``setup.py``'s data_files copied in place."""
    prefix = tmp_path_factory.mktemp("install")
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(ROOT)                               # setup.py globs relative to the checkout
        distribution = run_setup(str(ROOT / "setup.py"), stop_after="init")
    for folder, files in distribution.data_files:
        (prefix / folder).mkdir(parents=True, exist_ok=True)
        for name in files:
            shutil.copy(ROOT / name, prefix / folder)
    return prefix


@pytest.fixture
def share(installed, monkeypatch):
    """The installed share directory, with the install prefix on ``AMENT_PREFIX_PATH`` as a sourced workspace has."""
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(installed))
    return installed / "share" / package_share.PACKAGE


def test_setup_installs_the_launch_files_and_the_params_file_into_the_share_directory(share):
    assert sorted(p.name for p in (share / "launch").iterdir()) == sorted(LAUNCH_FILES)
    assert (share / launch_description.PARAMS_FILE).is_file()
    assert package_share.share_directory() == share


def test_the_predictor_launch_starts_one_node_with_the_installed_params_file(share):
    (node,) = predictor_nodes(share)
    assert node.node_arguments() == {
        "package": "promp_predictor_ros", "executable": "predictor_node", "name": NODE_NAME, "namespace": "",
        "parameters": [str(share / "config" / "predictor.yaml")], "remappings": [("observations", "/joint_states")],
        "output": "screen"}
    assert [a.name for a in PREDICTOR_ARGUMENTS] == ["namespace", "input_topic", "library", "input_type",
                                                     "params_file"]
    assert all(a.description for a in PREDICTOR_ARGUMENTS)


def test_launch_arguments_set_namespace_remapping_and_parameter_overrides(share, tmp_path):
    (tmp_path / "mine.yaml").write_text("/**:\n  ros__parameters:\n    method: baseline\n")
    (node,) = predictor_nodes(share, namespace="left_arm", input_topic="/left/tool_tip",
                              library="config/point_library.yaml", input_type="point",
                              params_file=str(tmp_path / "mine.yaml"))
    arguments = node.node_arguments()
    assert arguments["namespace"] == "left_arm" and arguments["name"] == NODE_NAME
    assert arguments["remappings"] == [("observations", "/left/tool_tip")]
    # The file first, the overrides after it: what is given on the command line wins.
    assert arguments["parameters"] == [str(tmp_path / "mine.yaml"),
                                       {"library_path": "config/point_library.yaml", "input_type": "point"}]
    (node,) = predictor_nodes(share, input_topic="")
    assert node.node_arguments()["remappings"] == []                  # the node's own 'observations'


def test_bad_launch_arguments_are_errors_naming_them(share, tmp_path):
    with pytest.raises(ValueError, match="unknown launch argument[(]s[)] input, namspace [(]known: namespace, "):
        predictor_nodes(share, namspace="x", input="y")
    with pytest.raises(ValueError, match="params file .*missing.yaml does not exist"):
        predictor_nodes(share, params_file=str(tmp_path / "missing.yaml"))
    with pytest.raises(ValueError, match=r"predictor.yaml does not exist \(is promp_predictor_ros installed"):
        predictor_nodes(tmp_path)
    with pytest.raises(ValueError, match="left_namespace and right_namespace are both 'arm'"):
        two_arms_nodes(share, left_namespace="arm", right_namespace="arm")


def test_two_arms_start_one_node_per_namespace_on_the_arm_topic(share):
    left, right = (node.node_arguments() for node in two_arms_nodes(share, right_library="right.npz"))
    assert (left["namespace"], right["namespace"]) == ("left_arm", "right_arm")
    assert left["name"] == right["name"] == NODE_NAME
    # A relative topic is resolved in the node's namespace: /left_arm/joint_states, /right_arm/joint_states.
    assert left["remappings"] == right["remappings"] == [("observations", "joint_states")]
    params = str(share / "config" / "predictor.yaml")
    assert left["parameters"] == [params] and right["parameters"] == [params, {"library_path": "right.npz"}]
    assert len({a.name for a in TWO_ARMS_ARGUMENTS}) == len(TWO_ARMS_ARGUMENTS) == 8


@pytest.mark.parametrize("name", sorted(LAUNCH_FILES))
def test_each_launch_file_is_a_thin_call_of_its_description(name):
    """The launch files need ROS 2's launch packages (not installed here): they are checked as source."""
    source = (ROOT / "launch" / name).read_text()
    tree = ast.parse(source, name)
    compile(tree, name, "exec")
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
                and node.module == "promp_predictor_ros.launch_description" for alias in node.names}
    assert imported == {"PACKAGE", *LAUNCH_FILES[name]}
    functions = [node.name for node in tree.body if isinstance(node, ast.FunctionDef)]
    assert functions == ["_nodes", "generate_launch_description"] and len(source.splitlines()) < 40


def test_a_library_path_is_found_as_given_else_in_the_share_directory(share, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert package_share.resolve_library_path("config/arm_library.npz") == share / "config" / "arm_library.npz"
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "arm_library.npz").write_bytes(b"")
    assert package_share.resolve_library_path("config/arm_library.npz") == Path("config/arm_library.npz")
    assert package_share.resolve_library_path("config/none.npz") == Path("config/none.npz")
    monkeypatch.delenv("AMENT_PREFIX_PATH")                               # nothing sourced: as given
    assert package_share.share_directory() is None
    assert package_share.resolve_library_path("config/point_library.yaml") == Path("config/point_library.yaml")


def test_a_colcon_install_has_the_launch_files_and_its_params_file_resolves(tmp_path):
    """As .ci/run builds it: colcon in a workspace whose src/ links to this checkout, then the install sourced."""
    colcon = Path(sys.executable).parent / "colcon"
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "promp_predictor_ros").symlink_to(ROOT)
    built = subprocess.run([str(colcon), "build", "--event-handlers", "console_cohesion-"], cwd=tmp_path,
                           stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stdout + built.stderr
    share = tmp_path / "install" / "promp_predictor_ros" / "share" / "promp_predictor_ros"
    assert sorted(p.name for p in (share / "launch").iterdir()) == sorted(LAUNCH_FILES)
    check = ("from ament_index_python.packages import get_package_share_directory as share\n"
             "from promp_predictor_ros.launch_description import predictor_nodes, two_arms_nodes\n"
             "import promp_predictor_ros\n"
             "print(promp_predictor_ros.__file__)\n"
             "print(*predictor_nodes(share('promp_predictor_ros'))[0].node_arguments()['parameters'])\n"
             "print(*[node.namespace for node in two_arms_nodes(share('promp_predictor_ros'))])\n")
    ran = subprocess.run(["bash", "-c", f"source install/setup.bash && {sys.executable} -c \"$0\"", check],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert ran.returncode == 0, ran.stderr
    assert ran.stdout.splitlines() == [
        str(tmp_path / f"install/promp_predictor_ros/lib/python{sys.version_info.major}.{sys.version_info.minor}"
            / "site-packages/promp_predictor_ros/__init__.py"),
        str(share / "config" / "predictor.yaml"), "left_arm right_arm"]
