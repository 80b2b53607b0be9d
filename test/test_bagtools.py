"""rosbag2 bags: round trips, movement splitting, offline and live replay, the replay CLI."""

import array
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import ros_domain_id
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import ColorRGBA, Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from promp_predictor_ros import bagtools
from promp_predictor_ros.bagtools import (
    TYPESTORE,
    BagError,
    BagWriter,
    demos_from_bag,
    from_rclpy,
    joint_state_message,
    movements_from_bag,
    observation_topic,
    point_stamped_message,
    read_events,
    read_markers,
    read_multi_arrays,
    read_observations,
    replay_offline,
    string_message,
    topic_types,
)
from promp_predictor_ros.cli import main
from promp_predictor_ros.cli_support import load_params_file
from promp_predictor_ros.core import ProMPLibrary
from promp_predictor_ros.core.timing import make_timed_predictor
from promp_predictor_ros.live_replay import replay_live
from promp_predictor_ros.session import stamp_seconds

ROOT = Path(__file__).resolve().parent.parent
RATE = 50.0
PERIOD_NS = 20_000_000
START_NS = 1_700_000_000 * 10**9
JOINTS = ["shoulder", "elbow"]


def bump(n: int, amplitude: float, sign: float = 1.0) -> np.ndarray:
    """A smooth out-and-back movement of two joints, (n, 2), at rest at both ends."""
    s = np.linspace(0.0, 1.0, n)
    profile = np.sin(np.pi * s) ** 2
    return np.c_[sign * amplitude * profile, amplitude * s ** 3 * (10 - 15 * s + 6 * s ** 2)]


def timeline(parts):
    """Samples and markers of a sequence of ('rest', seconds) and (name, values (n, 2)) parts.

    Returns the (n, 2) samples, the markers as (sample index, text) and each
    movement's (name, first index, last index).
    """
    values, markers, movements = [np.zeros((0, 2))], [], []
    position = np.zeros(2)
    for name, content in parts:
        start = sum(len(v) for v in values)
        if name == "rest":
            values.append(np.tile(position, (int(content * RATE), 1)))
            continue
        values.append(position + content)
        position = values[-1][-1]
        markers += [(start, f"start:{name}"), (start + len(content) - 1, "end")]
        movements.append((name, start, start + len(content) - 1))
    return np.concatenate(values), markers, movements


def write_joint_bag(path, values, markers=(), names=JOINTS):
    """JointStates at RATE from START_NS (log time = stamp + 1 ms) and markers on /markers."""
    with BagWriter(path) as bag:
        for k, row in enumerate(values):
            stamp = START_NS + k * PERIOD_NS
            bag.write("/joints", joint_state_message(stamp, names, row), stamp + 10**6)
        for k, text in markers:
            offset = -10**5 if text.startswith("start:") else 2 * 10**6
            bag.write("/markers", string_message(text), START_NS + k * PERIOD_NS + 10**6 + offset)
    return path


@pytest.fixture(scope="module")
def demo_bag(tmp_path_factory):
    """Two primitives, 'up' and 'down', three demos each, between rests, with markers."""
    parts = [("rest", 0.5)]
    for amplitude in (0.9, 1.0, 1.1):
        parts += [("up", bump(51, amplitude)), ("rest", 0.5), ("down", bump(61, amplitude, -1.0)), ("rest", 0.5)]
    values, markers, movements = timeline(parts)
    return write_joint_bag(tmp_path_factory.mktemp("bags") / "demos", values, markers), movements


@pytest.fixture(scope="module")
def library(demo_bag):
    demos, stamps, names = demos_from_bag(demo_bag[0], "/joints", marker_topic="/markers")
    return ProMPLibrary.train(demos, n_basis=10, timestamps=stamps, dof_names=names)


@pytest.fixture(scope="module")
def test_bag(tmp_path_factory):
    """One 'up' movement scaled by 1.2 and a novel one, with markers."""
    values, markers, movements = timeline([("rest", 0.3), ("up", bump(51, 1.2)), ("rest", 0.4),
                                           ("novel", bump(56, 0.8) * [1.0, -0.5]), ("rest", 0.3)])
    return write_joint_bag(tmp_path_factory.mktemp("bags") / "test", values, markers), movements


# ------------------------------------------------------------------ round trip
def test_round_trip_of_observations_and_markers(tmp_path):
    rng = np.random.default_rng(3)
    joints, points = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    with BagWriter(tmp_path / "bag") as bag:
        for k in range(20):
            stamp = START_NS + k * PERIOD_NS + 7
            bag.write("/js", joint_state_message(stamp, ["a", "b", "c"], joints[k], "base"), stamp + 5)
            bag.write("/tip", point_stamped_message(stamp, points[k], "table"), stamp + 6)
        bag.write("/m", string_message("start:wave"), START_NS)
    assert topic_types(tmp_path / "bag") == {"/js": "sensor_msgs/msg/JointState",
                                             "/tip": "geometry_msgs/msg/PointStamped", "/m": "std_msgs/msg/String"}
    observed = read_observations(tmp_path / "bag", "/js")
    assert [o.log_time for o in observed] == [START_NS + k * PERIOD_NS + 12 for k in range(20)]
    assert all(o.names == ("a", "b", "c") and o.frame_id == "base" for o in observed)
    np.testing.assert_array_equal([o.values for o in observed], joints)
    # Float seconds near 1.7e9 s resolve 0.24 us; the header itself keeps the nanoseconds.
    np.testing.assert_allclose([o.stamp for o in observed],
                               [(START_NS + k * PERIOD_NS + 7) / 1e9 for k in range(20)], rtol=0, atol=5e-7)
    headers = [m.header.stamp for _, _, _, m in bagtools.raw_messages(tmp_path / "bag", ["/js"])]
    assert [h.sec * 10**9 + h.nanosec for h in headers] == [START_NS + k * PERIOD_NS + 7 for k in range(20)]
    tips = read_observations(tmp_path / "bag", "/tip")
    assert all(o.names == ("x", "y", "z") and o.frame_id == "table" for o in tips)
    np.testing.assert_array_equal([o.values for o in tips], points)
    assert read_markers(tmp_path / "bag", "/m") == [bagtools.MovementMarker(START_NS, "start:wave")]


def test_rclpy_messages_are_written_as_rclpy_serializes_them(tmp_path):
    header = Header(frame_id="world")
    header.stamp.sec, header.stamp.nanosec = 12, 345
    trajectory = JointTrajectory(header=header, joint_names=["a", "b"], points=[
        JointTrajectoryPoint(positions=array.array("d", [0.5 * k, -k])) for k in range(4)])
    marker = Marker(header=header, ns="band", id=3, type=Marker.LINE_LIST, color=ColorRGBA(r=0.5, a=0.25))
    marker.points = [type(marker.pose.position)(x=1.0 * k, y=2.0, z=-0.5) for k in range(5)]
    markers = MarkerArray(markers=[marker])
    with BagWriter(tmp_path / "bag") as bag:
        bag.write("/trajectory", from_rclpy(trajectory), 1)
        bag.write("/markers", from_rclpy(markers), 2)
    read = {c.topic: raw for c, _, raw, _ in bagtools.raw_messages(tmp_path / "bag", ["/trajectory", "/markers"])}
    assert deserialize_message(read["/trajectory"], JointTrajectory) == trajectory
    assert deserialize_message(read["/markers"], MarkerArray) == deserialize_message(serialize_message(markers),
                                                                                     MarkerArray)


def test_existing_output_is_kept_unless_overwrite_and_a_bag(tmp_path):
    (tmp_path / "folder").mkdir()
    with pytest.raises(BagError, match="exists already and is not a rosbag2 folder; remove it"):
        BagWriter(tmp_path / "folder")
    with pytest.raises(BagError, match=r"not a rosbag2 folder; not replacing it \(--overwrite replaces bags only"):
        BagWriter(tmp_path / "folder", overwrite=True)
    write_joint_bag(tmp_path / "bag", np.zeros((3, 2)))
    with pytest.raises(BagError, match="exists already; choose another output or replace the bag with --overwrite"):
        BagWriter(tmp_path / "bag")
    with BagWriter(tmp_path / "bag", overwrite=True) as bag:
        bag.write("/joints", joint_state_message(START_NS, JOINTS, [1.0, 2.0]), START_NS)
    assert len(read_observations(tmp_path / "bag", "/joints")) == 1


def test_a_failed_write_leaves_the_old_bag_and_no_partial_output(tmp_path):
    write_joint_bag(tmp_path / "bag", np.zeros((3, 2)))
    with pytest.raises(RuntimeError, match="the replay failed"):
        with BagWriter(tmp_path / "bag", overwrite=True) as bag:
            bag.write("/joints", joint_state_message(START_NS, JOINTS, [1.0, 2.0]), START_NS)
            raise RuntimeError("the replay failed")
    assert len(read_observations(tmp_path / "bag", "/joints")) == 3               # the old bag, whole
    with pytest.raises(RuntimeError, match="the replay failed"):
        with BagWriter(tmp_path / "new") as bag:
            raise RuntimeError("the replay failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]                  # no partial output


# ------------------------------------------------------------------- splitting
def test_rest_gaps_split_movements_and_short_pauses_do_not(tmp_path):
    paused = np.concatenate([bump(31, 1.0)[:16], np.tile(bump(31, 1.0)[15], (5, 1)), bump(31, 1.0)[16:]])
    values, _, movements = timeline([("rest", 0.5), ("a", bump(41, 1.0)), ("rest", 0.4), ("b", paused),
                                     ("rest", 0.6), ("c", bump(41, -0.5)), ("rest", 0.5)])
    bag = write_joint_bag(tmp_path / "bag", values)
    found, names = movements_from_bag(bag, "/joints", rest_time=0.3, rest_speed=1e-3, primitive="reach")
    assert [m.primitive for m in found] == ["reach"] * 3
    # The rest speed chosen from the data (noise-free: the node's start_speed) splits them alike.
    found, names = movements_from_bag(bag, "/joints", rest_time=0.3, primitive="reach")
    assert names == JOINTS
    assert [m.primitive for m in found] == ["reach"] * 3
    # Each movement runs from the last rest sample before the motion (its first sample
    # repeats the rest position) to the first rest sample after it (its last sample).
    stamps = START_NS / 1e9 + np.arange(len(values)) / RATE
    for movement, (_, first, last) in zip(found, movements):
        assert movement.stamps[0] == pytest.approx(stamps[first], abs=1e-9)
        assert movement.stamps[-1] == pytest.approx(stamps[last], abs=1e-9)
        np.testing.assert_array_equal(movement.values, values[first:last + 1])
    demos, timestamps, _ = demos_from_bag(bag, "/joints", rest_time=0.3, primitive="reach")
    assert list(demos) == ["reach"] and len(demos["reach"]) == 3
    assert [len(t) for t in timestamps["reach"]] == [len(d) for d in demos["reach"]]
    # The node's default rest_time, 0.5 s, keeps the 0.4 s rest between a and b inside one movement.
    assert len(movements_from_bag(bag, "/joints", primitive="reach")[0]) == 2


def test_speed_noise_floor_is_the_fastest_step_of_the_stillest_window():
    rng = np.random.default_rng(4)
    stamps = np.cumsum(rng.uniform(0.015, 0.025, 200))        # median interval about 0.02 s
    values = np.cumsum(rng.normal(size=(200, 3)), axis=0)
    speeds = bagtools.step_speeds(stamps, values)
    np.testing.assert_allclose(speeds, np.linalg.norm(np.diff(values, axis=0), axis=1) / np.diff(stamps))
    window = int(round(0.5 / np.median(np.diff(stamps))))
    stillest = min(speeds[k:k + window].max() for k in range(len(speeds) - window + 1))
    assert bagtools.speed_noise_floor(stamps, speeds, 0.5) == stillest
    assert bagtools.speed_noise_floor(stamps[:10], speeds[:9], 0.5) is None        # shorter than a window
    assert bagtools.rest_speed_above_noise(None) == bagtools.START_SPEED == 0.05
    assert bagtools.rest_speed_above_noise(0.1) == pytest.approx(4 * 0.1)


@pytest.mark.parametrize("dofs", [1, 2, 7])
@pytest.mark.parametrize("noise", [0.0, 1e-4, 1e-3, 3e-3])
def test_rests_in_noise_are_found_above_the_noise_floor(dofs, noise):
    """Six movements between rests of 0.7 to 1.2 s; Gaussian noise of ``noise`` on every DoF, 50 Hz."""
    rng = np.random.default_rng(round(noise * 1e5) + dofs)
    parts = [("rest", 1.0)]
    for k in range(6):
        parts += [(f"m{k}", bump(51, 1.0 + 0.1 * k, (-1) ** k)), ("rest", rng.uniform(0.7, 1.2))]
    values, _, movements = timeline(parts)
    values = np.tile(values, (1, 4))[:, :dofs]
    noisy = values + rng.normal(0.0, noise, values.shape)
    stamps = np.arange(len(values)) / RATE
    split = bagtools.split_at_rests(stamps, noisy)
    assert split.estimated and split.rest_time == 0.5                 # the node's rest_time
    assert len(split.segments) == 6
    for segment, (_, first, last) in zip(split.segments, movements):
        # Each found movement lies within its true one, missing at most its slowest 0.2 s at either end.
        assert first <= segment.start <= first + 0.2 * RATE and last - 0.2 * RATE <= segment.stop - 1 <= last
    at_rest = np.ones(len(values) - 1, dtype=bool)
    for _, first, last in movements:
        at_rest[first:last] = False
    assert split.rest_speed > bagtools.step_speeds(stamps, noisy)[at_rest].max()
    if noise:
        # The old default rest speed, 1e-3/s, is below the noise and finds no rest: one movement.
        assert len(bagtools.split_at_rests(stamps, noisy, rest_speed=1e-3).segments) == 1


@pytest.mark.parametrize("bag, pieces", [("arm_demos", {}), ("arm_test", {}), ("point_demos", {}),
                                         ("point_test", {"circle": 3}), ("point_repeat", {})])
def test_bundled_bags_split_at_rests_into_their_marked_movements(bag, pieces):
    """Each marked movement is one movement between rests, found within 0.15 s of its ends (a slow one leaves
    and reaches its rest at low speed), but the circle at 0.7x of point_test: its pen stops for longer than the
    rest time where it starts and ends drawing, so splitting at rests cuts it in three."""
    found = bagtools.split_bag(ROOT / "bags" / bag, primitive="any")
    marked = bagtools.split_bag(ROOT / "bags" / bag, marker_topic="/movement_markers").movements
    assert found.marked == {"/movement_markers": len(marked)}
    cut, total = {}, 0
    for truth in marked:
        inside = [m for m in found.movements if truth.stamps[0] <= m.stamps[0] and m.stamps[-1] <= truth.stamps[-1]]
        assert 0 <= inside[0].stamps[0] - truth.stamps[0] <= 0.15
        assert 0 <= truth.stamps[-1] - inside[-1].stamps[-1] <= 0.15
        if len(inside) > 1:
            cut[truth.primitive] = len(inside)
        total += len(inside)
    assert cut == pieces and total == len(found.movements)         # every movement found is inside a marked one
    expected = "0.05/s (the node's start_speed" if bag.startswith("arm") else "x the noise floor"
    assert expected in found.rest_split.description


def test_markers_name_and_bound_movements(demo_bag):
    bag, movements = demo_bag
    demos, timestamps, names = demos_from_bag(bag, "/joints", marker_topic="/markers")
    assert names == JOINTS and list(demos) == ["up", "down"]
    assert [len(d) for d in demos["up"]] == [51] * 3 and [len(d) for d in demos["down"]] == [61] * 3
    first_up = movements[0]
    stamps = START_NS / 1e9 + np.arange(first_up[1], first_up[2] + 1) / RATE
    np.testing.assert_allclose(timestamps["up"][0], stamps, rtol=0, atol=1e-9)


def test_a_start_without_end_runs_to_the_next_start(tmp_path):
    values = np.c_[np.linspace(0.0, 1.0, 30), np.zeros(30)]
    bag = write_joint_bag(tmp_path / "bag", values, markers=[(5, "start:a"), (12, "start:b")])
    found, _ = movements_from_bag(bag, "/joints", marker_topic="/markers")
    assert [(m.primitive, len(m.stamps)) for m in found] == [("a", 7), ("b", 18)]


def test_an_unknown_marker_is_an_error(tmp_path):
    bag = write_joint_bag(tmp_path / "bag", np.zeros((10, 2)), markers=[(2, "begin:a")])
    with pytest.raises(BagError, match="marker 0 is 'begin:a', expected 'start:<primitive>' or 'end'"):
        demos_from_bag(bag, "/joints", marker_topic="/markers")


def test_events_come_in_log_time_order(demo_bag):
    events = list(read_events(demo_bag[0], "/joints", "/markers"))
    assert [e.log_time for e in events] == sorted(e.log_time for e in events)
    assert sum(isinstance(e, bagtools.MovementMarker) for e in events) == 12


# ------------------------------------------------------------------ replay
def offline_means(library, bag, movements):
    """The core fed directly: a fresh timed predictor per marked movement, fed the time since its first sample."""
    observations = read_observations(bag, "/joints")
    stamps = np.array([stamp_seconds(TYPESTORE.types["builtin_interfaces/msg/Time"](
        sec=(START_NS + k * PERIOD_NS) // 10**9, nanosec=(START_NS + k * PERIOD_NS) % 10**9))
        for k in range(len(observations))])
    values = np.array([o.values for o in observations])
    predictor = make_timed_predictor("library", library)
    means = []
    # The session starts a movement at the first sample after each start marker and
    # (start_mode 'service') at the very first sample; it ends once the time passes 1 + overrun of the
    # duration estimated after the sample before.
    starts = [0] + [first for _, first, _ in movements]
    ends = starts[1:] + [len(values)]
    for start, end in zip(starts, ends):
        predictor.reset()
        duration = library.duration
        for k in range(start, end):
            if (stamps[k] - stamps[start]) / duration > 1.2:
                break
            prediction = predictor.observe(stamps[k] - stamps[start], values[k])
            means.append(prediction.mean)
            duration = 1.0 / prediction.phase_rate
    return means


def test_offline_replay_writes_the_node_topics_and_the_core_predictions(tmp_path, library, test_bag):
    bag, movements = test_bag
    result = replay_offline(bag, library, tmp_path / "out", marker_topic="/markers")
    types = topic_types(tmp_path / "out")
    node = "/promp_predictor/"
    assert types == {"/joints": "sensor_msgs/msg/JointState", "/markers": "std_msgs/msg/String",
                     **{node + name: "std_msgs/msg/Float64MultiArray"
                        for name in ("mean", "lower", "upper", "variance", "phase", "coefficients", "timing")},
                     node + "trajectory": "trajectory_msgs/msg/JointTrajectory",
                     node + "markers": "visualization_msgs/msg/MarkerArray"}
    processed = result.counts["processed"]
    assert result.samples == len(read_observations(bag, "/joints"))
    assert result.written["/joints"] == result.samples
    for name in ("mean", "lower", "upper", "variance", "phase", "coefficients", "timing"):
        assert result.written[node + name] == processed, name
    means = read_multi_arrays(tmp_path / "out", node + "mean")
    expected = offline_means(library, bag, movements)
    assert len(means) == len(expected) == processed
    for got, want in zip(means, expected):
        np.testing.assert_array_equal(got, want)
    variances = read_multi_arrays(tmp_path / "out", node + "variance")
    lower = read_multi_arrays(tmp_path / "out", node + "lower")
    upper = read_multi_arrays(tmp_path / "out", node + "upper")
    np.testing.assert_allclose(upper[-1] - means[-1], 2.0 * np.sqrt(variances[-1]))
    np.testing.assert_allclose(means[-1] - lower[-1], 2.0 * np.sqrt(variances[-1]))


def test_offline_replay_of_points_writes_a_path(tmp_path):
    s = np.linspace(0.0, 1.0, 41)
    demos = {"arc": [np.c_[np.cos(np.pi * s) * a, np.sin(np.pi * s) * a, 0.1 * s] for a in (0.9, 1.0, 1.1)]}
    library = ProMPLibrary.train(demos, n_basis=8, timestamps={"arc": [s * 0.8] * 3}, dof_names=["x", "y", "z"])
    with BagWriter(tmp_path / "bag") as bag:
        for k, xyz in enumerate(demos["arc"][1]):
            stamp = START_NS + k * PERIOD_NS
            bag.write("/tip", point_stamped_message(stamp, xyz, "table"), stamp)
    result = replay_offline(tmp_path / "bag", library, tmp_path / "out", parameters={"display_rate": 0.0})
    assert topic_types(tmp_path / "out")["/promp_predictor/path"] == "nav_msgs/msg/Path"
    assert result.written["/promp_predictor/path"] == result.counts["processed"] == 41
    paths = [m for _, _, _, m in bagtools.raw_messages(tmp_path / "out", ["/promp_predictor/path"])]
    assert paths[0].header.frame_id == "table"
    means = read_multi_arrays(tmp_path / "out", "/promp_predictor/mean")
    assert means[-1].shape == (100, 3)     # point_axes follows the library's x, y, z


def test_replay_parameters_reach_the_session(tmp_path, library, test_bag):
    result = replay_offline(test_bag[0], library, tmp_path / "out", marker_topic="/markers",
                            parameters={"publish_rate": 10.0, "method": "baseline", "horizon": 20,
                                        "library_path": "ignored.npz"})
    assert result.counts["published"] < result.counts["processed"]
    assert result.written["/promp_predictor/mean"] == result.counts["published"]
    assert read_multi_arrays(tmp_path / "out", "/promp_predictor/mean")[0].shape == (20, 2)
    with pytest.raises(BagError, match="input_type is 'point'"):
        replay_offline(test_bag[0], library, tmp_path / "other", parameters={"input_type": "point"})
    with pytest.raises(ValueError, match="forgetting_factor"):
        replay_offline(test_bag[0], library, tmp_path / "third", parameters={"forgetting_factor": 2.0})


# ------------------------------------------------------------------------ CLI
def test_cli_replay_and_train_from_a_bag(tmp_path, demo_bag, test_bag, library, capsys):
    assert main(["train", "--bag", str(demo_bag[0]), "--topic", "/joints", "--marker-topic", "/markers",
                 "--n-basis", "10", "--out", str(tmp_path / "lib.npz")]) == 0
    trained = ProMPLibrary.load(tmp_path / "lib.npz")
    assert trained.names == ("up", "down") and trained.dof_names == tuple(JOINTS)
    np.testing.assert_array_equal(trained.stacked_means(), library.stacked_means())
    assert main(["train", "--bag", str(demo_bag[0]), "--marker-topic", "/markers", "--n-basis", "10",
                 "--out", str(tmp_path / "lib_of_the_only_topic.npz")]) == 0       # no --topic: the bag's only one
    np.testing.assert_array_equal(ProMPLibrary.load(tmp_path / "lib_of_the_only_topic.npz").stacked_means(),
                                  library.stacked_means())
    assert main(["replay", str(test_bag[0]), "--library", str(tmp_path / "lib.npz"), "--out",
                 str(tmp_path / "out"), "--marker-topic", "/markers"]) == 0
    out = capsys.readouterr().out
    assert f"wrote {tmp_path / 'out'}" in out and "dropped: none" in out


def test_cli_train_at_rests_says_how_many_movements_and_warns_when_the_markers_differ(tmp_path, capsys):
    bag = ROOT / "bags/point_demos"
    assert main(["train", "--bag", str(bag), "--primitive", "pen", "--out", str(tmp_path / "pen.npz")]) == 0
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [
        "train: 24 movements on /tool_tip between rests of 0.5 s at or below 0.0538/s (4 x the noise floor "
        "0.0135/s; the node's start_mode 'motion' needs start_speed this high too)"]
    assert "pen (24 demos" in captured.out and ProMPLibrary.load(tmp_path / "pen.npz")["pen"].n_demos == 24

    assert main(["train", "--bag", str(bag), "--primitive", "pen", "--rest-speed", "1e-3",
                 "--out", str(tmp_path / "one.npz")]) == 0
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [
        "train: 1 movement on /tool_tip between rests of 0.5 s at or below 0.001/s (given; noise floor 0.0135/s)",
        "promp-predictor: warning: /movement_markers marks 24 movements, the split at rests found 1: train with "
        "--marker-topic /movement_markers to use the markers, or set --rest-speed / --rest-time",
        "promp-predictor: warning: 1 movement between rests: if the bag holds several, set --rest-speed above "
        "the speed of its rests or lower --rest-time",
        "promp-predictor: warning: primitive 'pen' has 1 demonstration: its covariance is only the "
        "regularization, so its band does not say how the movement varies; train it from several"]
    assert "pen (1 demos" in captured.out

    assert main(["train", "--bag", str(bag), "--marker-topic", "/movement_markers",
                 "--out", str(tmp_path / "marked.npz")]) == 0
    assert capsys.readouterr().err.splitlines() == ["train: 24 movements marked on /movement_markers"]


def test_cli_replay_takes_the_library_from_the_params_file(tmp_path, test_bag, library, capsys):
    library.save(tmp_path / "lib.npz")
    (tmp_path / "params.yaml").write_text(f"promp_predictor:\n  ros__parameters:\n    library_path: "
                                          f"{tmp_path / 'lib.npz'}\n    horizon: 20\n")
    assert main(["replay", str(test_bag[0]), "--params", str(tmp_path / "params.yaml"), "--marker-topic", "/markers",
                 "--out", str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    assert captured.err.splitlines()[-1] == f"replay: library {tmp_path / 'lib.npz'} (library_path of --params)"
    expected = replay_offline(test_bag[0], library, tmp_path / "expected", marker_topic="/markers",
                              parameters={"horizon": 20})
    replayed = read_multi_arrays(tmp_path / "out", "/promp_predictor/mean")
    assert len(replayed) == expected.counts["published"] and replayed[0].shape == (20, 2)
    for got, want in zip(replayed, read_multi_arrays(tmp_path / "expected", "/promp_predictor/mean")):
        np.testing.assert_array_equal(got, want)
    # The rest before the first marker is a movement of the session (start_mode 'service'), not of the bag.
    assert expected.counts["movements"] == 3 and expected.movements_before_markers == 1
    assert captured.out.splitlines()[-1].startswith("movements 2 (and 1 before the first marker), processed ")


@pytest.mark.parametrize("arguments, message", [
    (["replay", "{tmp}/missing", "--library", "{lib}", "--out", "{tmp}/out"], "missing: no such bag"),
    (["replay", "{tmp}", "--library", "{lib}", "--out", "{tmp}/out"], "a folder without metadata.yaml"),
    (["replay", "{bag}", "--library", "{lib}", "--out", "{tmp}/out", "--topic", "/nope"],
     "no topic '/nope' (topics: "),
    (["replay", "{bag}", "--library", "{lib}", "--out", "{tmp}/out", "--topic", "/markers"],
     "topic '/markers' is std_msgs/msg/String, expected sensor_msgs/msg/JointState"),
    (["replay", "{bag}", "--library", "{lib}", "--out", "{tmp}/out", "--marker-topic", "/joints"],
     "topic '/joints' is sensor_msgs/msg/JointState, expected std_msgs/msg/String"),
    (["replay", "{bag}", "--library", "{arm}", "--out", "{tmp}/out"],
     "has joints shoulder, elbow; the library has 7 DoFs"),
    (["replay", "{bag}", "--out", "{tmp}/out"], "replay: give --library, or --params with a library_path"),
    (["replay", "{bag}", "--library", "{tmp}/garbage.npz", "--out", "{tmp}/out"],
     "garbage.npz: not a readable .npz file (not a zip archive of .npy arrays"),
    (["replay", "{bag}", "--live", "--library", "{lib}", "--out", "{tmp}/out"], "are for the offline replay"),
    (["replay", "{bag}", "--library", "{lib}", "--out", "{bag}"], "exists already; choose another output or "
                                                                     "replace the bag with --overwrite"),
    (["train", "--bag", "{tmp}/missing", "--topic", "/joints", "--out", "{tmp}/lib.npz"], "no such bag"),
    (["train", "--bag", "{bag}", "--topic", "/nope", "--out", "{tmp}/lib.npz"], "no topic '/nope'"),
    # NaN and inf rests said "cannot convert float NaN to integer", or found no movement "at or below inf/s".
    (["train", "--bag", "{bag}", "--rest-time", "nan", "--out", "{tmp}/lib.npz"],
     "rest_time and rest_speed must be finite and > 0, got nan and None"),
    (["train", "--bag", "{bag}", "--rest-speed", "inf", "--out", "{tmp}/lib.npz"],
     "rest_time and rest_speed must be finite and > 0, got 0.5 and inf"),
    (["replay", "{bag}", "--live", "--wait", "0", "--out", "{tmp}/out"],
     "--wait must be a finite number of seconds > 0, got 0.0"),
    # --wait reaches the live replay (a node's first start compiles for about 40 s; the wait was fixed at 30 s).
    (["replay", "{bag}", "--live", "--node", "/nobody_waited_for", "--wait", "0.5", "--out", "{tmp}/out"],
     "no node '/nobody_waited_for' subscribed to '/joints' and publishing predictions within 0.5 s"),
    # The YAML parser's error spans several lines.
    (["replay", "{tmp}/broken", "--library", "{lib}", "--out", "{tmp}/out"],
     "broken: not a readable rosbag2 bag (Could not load YAML"),
])
def test_cli_errors_exit_2_with_one_line(tmp_path, test_bag, library, capsys, arguments, message):
    library.save(tmp_path / "lib.npz")
    (tmp_path / "garbage.npz").write_bytes(b"not an archive at all")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n")
    values = {"tmp": tmp_path, "bag": test_bag[0], "lib": tmp_path / "lib.npz", "arm": ROOT / "config/arm_library.npz"}
    assert main([a.format(**values) for a in arguments]) == 2
    err = capsys.readouterr().err
    assert err.startswith("promp-predictor: error: ") and message in err and err.count("\n") == 1


@pytest.mark.parametrize("parameter, message", [
    ("frame_id: 3", "frame_id must be a string, got 3"),
    ("joint_names: shoulder", "joint_names must be a list of joint names, got 'shoulder'"),
    ("joint_names: [shoulder, shoulder]", "joint_names lists shoulder more than once"),
    ("horizon: -3", "parameter 'horizon' must be in"),
    ("input_type: point", "input_type is 'point'"),
])
def test_cli_replay_params_file_errors_exit_2_with_one_line(tmp_path, test_bag, library, capsys, parameter, message):
    library.save(tmp_path / "lib.npz")
    (tmp_path / "params.yaml").write_text(f"promp_predictor:\n  ros__parameters:\n    {parameter}\n")
    assert main(["replay", str(test_bag[0]), "--library", str(tmp_path / "lib.npz"), "--params",
                 str(tmp_path / "params.yaml"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("promp-predictor: error: ") and message in err and err.count("\n") == 1


# ----------------------------------------------------------------------- live
def test_live_replay_records_what_a_running_node_publishes(tmp_path, library, test_bag):
    """The node runs as its own process, as in use: in-process it would share the GIL with the replay."""
    library.save(tmp_path / "lib.npz")
    domain_id = ros_domain_id()
    node = subprocess.Popen(
        [sys.executable, "-m", "promp_predictor_ros.node", "--ros-args", "-p", f"library_path:={tmp_path / 'lib.npz'}",
         "-p", "display_rate:=5.0", "-r", "observations:=/joints", "-r", "__node:=bag_replay_test"],
        env={**os.environ, "ROS_DOMAIN_ID": str(domain_id)}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    try:
        result = replay_live(test_bag[0], tmp_path / "live", marker_topic="/markers", node="/bag_replay_test",
                             settle_time=0.5, discovery_timeout=30.0, domain_id=domain_id)
    finally:
        node.send_signal(signal.SIGINT)
        log = node.communicate(timeout=30)[0]
    assert node.returncode == 0, log
    expected = replay_offline(test_bag[0], library, tmp_path / "offline", marker_topic="/markers")
    assert result.samples == expected.samples
    assert result.written["/joints"] == result.samples and result.written["/markers"] == 4
    live = read_multi_arrays(tmp_path / "live", "/bag_replay_test/mean")
    offline = read_multi_arrays(tmp_path / "offline", "/promp_predictor/mean")
    assert len(live) == len(offline) == expected.counts["processed"]
    for got, want in zip(live, offline):
        np.testing.assert_array_equal(got, want)


def test_live_replay_into_a_node_on_the_default_input_says_to_remap_it(tmp_path, library, test_bag):
    """A node started without ``-r observations:=...`` publishes, but not from the bag's topic."""
    library.save(tmp_path / "lib.npz")
    node = subprocess.Popen(
        [sys.executable, "-m", "promp_predictor_ros.node", "--ros-args", "-p", f"library_path:={tmp_path / 'lib.npz'}",
         "-r", "__node:=unremapped_test"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        started = [node.stdout.readline()]
        while started[-1] and "library" not in started[-1]:      # its start-up line: it is up
            started.append(node.stdout.readline())
        with pytest.raises(BagError) as raised:
            replay_live(test_bag[0], tmp_path / "live", node="/unremapped_test", discovery_timeout=5.0,
                        domain_id=ros_domain_id())
    finally:
        node.send_signal(signal.SIGINT)
        log = "".join(started) + node.communicate(timeout=30)[0]
    assert node.returncode == 0, log
    assert str(raised.value) == ("'/unremapped_test' publishes predictions but nothing subscribed to '/joints' "
                                 "within 5 s: the node listens on its 'observations', so start it with "
                                 "-r observations:=/joints")


def test_live_replay_without_a_node_fails_with_a_reason(tmp_path, test_bag):
    with pytest.raises(BagError, match="no node '/nobody' subscribed to '/joints'"):
        replay_live(test_bag[0], tmp_path / "live", node="/nobody", discovery_timeout=0.5,
                    domain_id=ros_domain_id())


def test_live_replay_with_overwrite_keeps_the_old_bag_when_no_node_answers(tmp_path, test_bag):
    old = write_joint_bag(tmp_path / "live", np.zeros((3, 2)))
    with pytest.raises(BagError, match="no node '/nobody'"):
        replay_live(test_bag[0], old, node="/nobody", discovery_timeout=0.5, domain_id=ros_domain_id(),
                    overwrite=True)
    assert len(read_observations(old, "/joints")) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["live"]


# ---------------------------------------------------------------- without rclpy
#: A sitecustomize that makes every import of rclpy fail, as in an environment without ROS 2's client library.
WITHOUT_RCLPY = """
import sys


class WithoutRclpy:
    def find_spec(self, name, path=None, target=None):
        if name == "rclpy" or name.startswith("rclpy."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


sys.meta_path.insert(0, WithoutRclpy())
"""


def run_without_rclpy(tmp_path, *arguments):
    """Run ``python *arguments`` where ``import rclpy`` fails."""
    site = tmp_path / "without_rclpy"
    site.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text(WITHOUT_RCLPY)
    path = os.pathsep.join([str(site)] + [p for p in [os.environ.get("PYTHONPATH")] if p])
    return subprocess.run([sys.executable, *map(str, arguments)], capture_output=True, text=True, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": path}, timeout=300)


def bag_contents(bag) -> list:
    """Every message of a bag as (topic, type, log time, CDR bytes), in log-time order."""
    return [(connection.topic, connection.msgtype, log_time, bytes(rawdata))
            for connection, log_time, rawdata, _ in bagtools.raw_messages(bag, list(topic_types(bag)))]


def test_without_rclpy_import_rclpy_fails(tmp_path):
    result = run_without_rclpy(tmp_path, "-c", "import rclpy")
    assert result.returncode == 1 and "ModuleNotFoundError: No module named 'rclpy'" in result.stderr


@pytest.mark.parametrize("demos, test, topic, library_file, input_parameters", [
    ("arm_demos", "arm_test", "/joint_states", "arm_library.npz", {"input_type": "joint_state"}),
    ("point_demos", "point_test", "/tool_tip", "point_library.yaml", {"input_type": "point", "point_axes": "xyz"})])
def test_train_from_a_bag_and_offline_replay_work_without_rclpy(tmp_path, demos, test, topic, library_file,
                                                                input_parameters):
    cli = ["-m", "promp_predictor_ros.cli"]
    trained = run_without_rclpy(tmp_path, *cli, "train", "--bag", ROOT / "bags" / demos, "--topic", topic,
                                "--marker-topic", "/movement_markers", "--out", tmp_path / "trained.npz")
    assert trained.returncode == 0, trained.stderr
    assert f"wrote {tmp_path / 'trained.npz'}: 3 primitives" in trained.stdout
    library, bundled = ProMPLibrary.load(tmp_path / "trained.npz"), ProMPLibrary.load(ROOT / "config" / library_file)
    assert library.names == bundled.names and library.dof_names == bundled.dof_names
    np.testing.assert_allclose(library.stacked_means(), bundled.stacked_means(), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(library.stacked_covariances(), bundled.stacked_covariances(), rtol=1e-12, atol=1e-15)

    # The node's params file with the input of this bag.
    parameters = {**load_params_file(ROOT / "config/predictor.yaml"), **input_parameters}
    (tmp_path / "params.yaml").write_text(yaml.safe_dump({"promp_predictor": {"ros__parameters": parameters}}))
    bag = ROOT / "bags" / test
    replayed = run_without_rclpy(tmp_path, *cli, "replay", bag, "--library", ROOT / "config" / library_file,
                                 "--marker-topic", "/movement_markers", "--params", tmp_path / "params.yaml",
                                 "--out", tmp_path / "replayed")
    assert replayed.returncode == 0, replayed.stderr
    expected = replay_offline(bag, bundled, tmp_path / "expected", marker_topic="/movement_markers",
                              parameters=parameters)
    # The bag's twelve movements; the session's thirteenth is the rest before the first marker.
    assert expected.counts["movements"] == 13 and expected.movements_before_markers == 1
    assert (f"movements 12 (and 1 before the first marker), processed {expected.counts['processed']}, idle "
            f"{expected.counts['idle']}, dropped: none") in replayed.stdout.splitlines()
    assert replayed.stdout.splitlines()[-1].startswith("learning (suggest): added ")
    # Every prediction message the node's topics carry, byte for byte as the in-process replay writes them.
    assert topic_types(tmp_path / "replayed") == topic_types(tmp_path / "expected")
    assert bag_contents(tmp_path / "replayed") == bag_contents(tmp_path / "expected")


def test_live_replay_without_rclpy_exits_2_with_one_line(tmp_path):
    result = run_without_rclpy(tmp_path, "-m", "promp_predictor_ros.cli", "replay", ROOT / "bags/arm_test", "--live",
                               "--out", tmp_path / "live")
    assert result.returncode == 2
    assert result.stderr.splitlines() == ["promp-predictor: error: replay --live needs rclpy, which is not installed "
                                          "here (pip install -r requirements.txt)"]
    assert not (tmp_path / "live").exists()


# -------------------------------------------------------------- bundled bags
@pytest.mark.parametrize("bag, topic, library_file", [("arm_demos", "/joint_states", "arm_library.npz"),
                                                      ("point_demos", "/tool_tip", "point_library.yaml")])
def test_bundled_libraries_are_trained_from_the_bundled_demo_bags(bag, topic, library_file):
    demos, stamps, names = demos_from_bag(ROOT / "bags" / bag, topic, marker_topic="/movement_markers")
    assert sorted(len(group) for group in demos.values()) == [8, 8, 8]
    trained = ProMPLibrary.train(demos, n_basis=25, timestamps=stamps, dof_names=names)
    bundled = ProMPLibrary.load(ROOT / "config" / library_file)
    assert bundled.names == trained.names and bundled.dof_names == trained.dof_names
    np.testing.assert_allclose(bundled.stacked_means(), trained.stacked_means(), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(bundled.stacked_covariances(), trained.stacked_covariances(), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("bag", ["arm_demos", "arm_test", "point_demos", "point_test", "point_repeat"])
def test_bundled_bags_are_small_rosbag2_folders_with_markers(bag):
    folder = ROOT / "bags" / bag
    assert sorted(p.name for p in folder.iterdir()) == sorted(["metadata.yaml", f"{bag}.mcap"])
    assert sum(p.stat().st_size for p in folder.iterdir()) < 1_000_000
    movements, _ = movements_from_bag(folder, observation_topic(folder), marker_topic="/movement_markers")
    assert len(movements) == {"demos": 24, "test": 12, "repeat": 3}[bag.split("_")[1]]
