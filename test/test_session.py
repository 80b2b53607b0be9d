"""PredictionSession: the node's behaviour without ROS."""

from types import SimpleNamespace

import numpy as np
import pytest

from promp_predictor_ros.core import PARAMETERS, LibraryFormatError, Method, ProMPLibrary, make_predictor
from promp_predictor_ros.node_interface import InputType
from promp_predictor_ros.session import (
    CHOICES,
    DROP_REASONS,
    DropReason,
    EndReason,
    PredictionSession,
    SampleError,
    StartMode,
    Status,
    joint_positions,
    point_coordinates,
    stamp_seconds,
)

DURATION = 2.0
RATE = 50.0
START = 1000.0


@pytest.fixture(scope="module")
def library():
    """Two 2-DoF primitives of 2 s each, trained on slightly varied demos."""
    phase = np.linspace(0.0, 1.0, 101)
    demos = {
        "up": [np.c_[np.sin(np.pi * phase) * a, phase * a] for a in (0.9, 1.0, 1.1)],
        "down": [np.c_[-np.sin(np.pi * phase) * a, -phase * a] for a in (0.9, 1.0, 1.1)],
    }
    stamps = {name: [phase * DURATION] * 3 for name in demos}
    return ProMPLibrary.train(demos, n_basis=12, timestamps=stamps, dof_names=["shoulder", "elbow"])


def movement(n=None, rate=RATE, start=START):
    """Stamps and values of the 'up' movement sampled at ``rate`` Hz from ``start``."""
    n = int(DURATION * rate) + 1 if n is None else n
    stamps = start + np.arange(n) / rate
    phase = (stamps - start) / DURATION
    return stamps, np.c_[np.sin(np.pi * phase) * 1.05, phase * 1.05]


def joint_state(stamp, names, positions):
    sec = int(np.floor(stamp))
    return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=round((stamp - sec) * 1e9))),
                           name=list(names), position=list(positions))


def test_predictions_equal_the_core_fed_directly(library):
    session = PredictionSession(library)
    core = make_predictor("library", library)
    stamps, values = movement()
    for stamp, sample in zip(stamps, values):
        outcome = session.step(stamp, sample)
        expected = core.update((stamp - START) / DURATION, sample)
        assert outcome.publish
        np.testing.assert_array_equal(outcome.prediction.mean, expected.mean)
        np.testing.assert_array_equal(outcome.prediction.variance, expected.variance)
    assert session.counts["processed"] == session.counts["published"] == len(stamps)


def test_phase_uses_library_duration_or_parameter(library):
    session = PredictionSession(library)
    session.step(START, [0.0, 0.0])
    assert session.step(START + 0.5, [0.1, 0.1]).phase == pytest.approx(0.25)
    session = PredictionSession(library, duration=4.0)
    session.step(START, [0.0, 0.0])
    assert session.step(START + 0.5, [0.1, 0.1]).phase == pytest.approx(0.125)


def test_service_mode_ends_at_overrun_and_waits_for_reset(library):
    session = PredictionSession(library, start_mode="service", overrun=0.1)
    first = session.step(START, [0.0, 0.0])
    assert first.started and first.publish
    assert session.step(START + DURATION * 1.09, [0.0, 0.0]).publish          # phase 1.09: still in
    ended = session.step(START + DURATION * 1.11, [0.0, 0.0])
    assert (ended.status, ended.ended) == ("idle", "overrun")
    assert session.step(START + DURATION * 1.2, [0.0, 0.0]).status == "idle"
    session.reset()
    restarted = session.step(START + 10.0, [0.0, 0.0])
    assert restarted.started and restarted.phase == 0.0
    assert session.counts["movements"] == 2 and session.counts["idle"] == 2


def test_first_sample_mode_restarts_after_the_end(library):
    session = PredictionSession(library, start_mode="first_sample", overrun=0.0)
    session.step(START, [0.0, 0.0])
    outcome = session.step(START + DURATION * 1.5, [0.0, 0.0])
    assert outcome.ended == "overrun" and outcome.started and outcome.phase == 0.0
    assert session.movement_start == START + DURATION * 1.5


def test_motion_mode_starts_on_motion_after_rest_and_ends_after_rest_time(library):
    session = PredictionSession(library, start_mode="motion", start_speed=0.05, rest_time=0.3)
    rest_stamps = START + np.arange(10) / RATE
    for stamp in rest_stamps:
        assert session.step(stamp, [0.0, 0.0]).status == "idle"
    stamps, values = movement(start=rest_stamps[-1])
    outcomes = [session.step(stamp, sample) for stamp, sample in zip(stamps[1:], values[1:])]
    assert outcomes[0].started
    assert session.movement_start == rest_stamps[-1]                      # the last rest sample is phase 0
    assert outcomes[0].prediction.n_observations == 2
    assert all(o.publish for o in outcomes)
    end = stamps[-1]
    rest = [session.step(end + (k + 1) / RATE, values[-1]) for k in range(int(0.5 * RATE))]
    ended_at = next(k for k, o in enumerate(rest) if o.ended)
    assert rest[ended_at].ended == "rest"
    assert (ended_at + 1) / RATE == pytest.approx(0.3, abs=1.5 / RATE)
    assert all(o.publish for o in rest[:ended_at]) and all(o.status == "idle" for o in rest[ended_at:])
    assert session.counts["movements"] == 1


def test_motion_mode_does_not_start_while_already_moving(library):
    session = PredictionSession(library, start_mode="motion", start_speed=0.05)
    stamps, values = movement()
    outcomes = [session.step(stamp, sample) for stamp, sample in zip(stamps[:20], values[:20])]
    assert all(o.status == "idle" for o in outcomes)


@pytest.mark.parametrize("sample, reason", [
    ([np.nan, 0.0], "non_finite"),
    ([0.0, np.inf], "non_finite"),
    ([0.0, 0.0, 0.0], "dof_mismatch"),
])
def test_bad_values_are_dropped_and_counted(library, sample, reason):
    session = PredictionSession(library)
    session.step(START, [0.0, 0.0])
    outcome = session.step(START + 0.1, sample)
    assert (outcome.status, outcome.reason) == ("dropped", reason)
    assert outcome.detail
    assert session.drops[reason] == 1 and sum(session.drops.values()) == 1
    assert session.step(START + 0.2, [0.1, 0.1]).prediction.n_observations == 2   # the movement goes on


def test_stamp_not_after_the_previous_is_dropped(library):
    session = PredictionSession(library)
    session.step(START + 1.0, [0.0, 0.0])
    assert session.step(START + 0.5, [0.0, 0.0]).reason == "stamp_not_increasing"
    assert session.step(START + 1.0, [0.0, 0.0]).reason == "stamp_not_increasing"
    assert session.drops["stamp_not_increasing"] == 2
    session.reset()
    assert session.step(START, [0.0, 0.0]).started                        # reset forgets the last stamp


def test_message_level_drops_are_counted(library):
    session = PredictionSession(library, joint_names=["elbow", "shoulder"])
    missing = session.step_message(joint_state(START, ["shoulder"], [0.1]))
    mismatch = session.step_message(joint_state(START, ["shoulder", "elbow"], [0.1]))
    good = session.step_message(joint_state(START, ["shoulder", "wrist", "elbow"], [0.1, 9.0, 0.2]))
    assert (missing.reason, mismatch.reason, good.status) == ("missing_joint", "length_mismatch", "published")
    assert session.counts["received"] == 3
    assert session.drops == {**dict.fromkeys(DROP_REASONS, 0), "missing_joint": 1, "length_mismatch": 1}
    expected = make_predictor("library", library).update(0.0, [0.2, 0.1])          # elbow, shoulder
    np.testing.assert_array_equal(good.prediction.mean, expected.mean)


def test_extraction_helpers():
    np.testing.assert_array_equal(joint_positions(["a", "b", "c"], [1.0, 2.0, 3.0], ["c", "a"]), [3.0, 1.0])
    np.testing.assert_array_equal(joint_positions(["a", "b"], [1.0, 2.0]), [1.0, 2.0])
    with pytest.raises(SampleError) as error:
        joint_positions(["a"], [1.0], ["a", "z"])
    assert error.value.reason == "missing_joint" and "z" in str(error.value)
    np.testing.assert_array_equal(point_coordinates(SimpleNamespace(x=1.0, y=2.0, z=3.0), "zx"), [3.0, 1.0])
    assert stamp_seconds(SimpleNamespace(sec=12, nanosec=500_000_000)) == 12.5


def test_input_selection_must_match_the_library(library):
    with pytest.raises(ValueError, match="joint_names selects 3 values"):
        PredictionSession(library, joint_names=["a", "b", "c"])
    with pytest.raises(ValueError, match="joint_names lists elbow more than once"):
        PredictionSession(library, joint_names=["elbow", "elbow"])
    with pytest.raises(ValueError, match="joint_names must be a list of joint names, got 'elbow'"):
        PredictionSession(library, joint_names="elbow")
    with pytest.raises(ValueError, match="point_axes"):
        PredictionSession(library, input_type="point", point_axes="xx")
    with pytest.raises(ValueError, match="point_axes"):
        PredictionSession(library, input_type="point", point_axes=12)
    with pytest.raises(ValueError, match="input_type"):
        PredictionSession(library, input_type="pose")


def test_publish_rate_limits_by_stamp_time(library):
    session = PredictionSession(library, publish_rate=10.0)
    stamps, values = movement(n=51, rate=RATE)                            # 1 s at 50 Hz
    outcomes = [session.step(stamp, sample) for stamp, sample in zip(stamps, values)]
    published = [stamp for stamp, o in zip(stamps, outcomes) if o.publish]
    assert len(published) == 11
    np.testing.assert_allclose(np.diff(published), 0.1)
    assert all(o.prediction is not None for o in outcomes)                # every sample updates the predictor
    assert session.counts["processed"] == 51 and session.counts["published"] == 11


def test_display_rate_thins_the_published_predictions(library):
    session = PredictionSession(library, display_rate=5.0)
    stamps, values = movement(n=51, rate=RATE)
    outcomes = [session.step(stamp, sample) for stamp, sample in zip(stamps, values)]
    assert all(o.publish for o in outcomes)
    np.testing.assert_allclose(np.diff([stamp for stamp, o in zip(stamps, outcomes) if o.display]), 0.2)
    session = PredictionSession(library, display_rate=0.0)
    assert all(session.step(stamp, sample).display for stamp, sample in zip(stamps, values))


def test_live_parameter_change_is_all_or_nothing(library):
    session = PredictionSession(library)
    before = dict(session.parameters)
    with pytest.raises(ValueError, match="approach_decay"):
        session.configure(forgetting_factor=0.5, approach_decay=-1.0)
    with pytest.raises(ValueError, match="start_mode"):
        session.configure(band_sigma=1.0, start_mode="sometimes")
    with pytest.raises(ValueError, match="unknown parameter 'gain'"):
        session.configure(gain=1.0)
    assert session.parameters == before
    assert session.predictor.params == session.predictor_parameters()
    session.configure(forgetting_factor=0.5, horizon=20)
    assert session.predictor.params["forgetting_factor"] == 0.5
    assert session.step(START, [0.0, 0.0]).prediction.mean.shape == (20, 2)


def test_band_uses_band_sigma(library):
    session = PredictionSession(library, band_sigma=3.0)
    prediction = session.step(START, [0.0, 0.0]).prediction
    lower, upper = session.band(prediction)
    np.testing.assert_allclose(upper - lower, 6.0 * np.sqrt(prediction.variance))


def test_method_switch_mid_movement_replays_the_movement(library):
    session = PredictionSession(library)
    stamps, values = movement()
    for stamp, sample in zip(stamps[:40], values[:40]):
        session.step(stamp, sample)
    session.configure(method="baseline")
    switched = session.step(stamps[40], values[40])
    baseline = make_predictor("baseline", library, **session.predictor_parameters())
    for stamp, sample in zip(stamps[:41], values[:41]):
        expected = baseline.update((stamp - START) / DURATION, sample)
    assert switched.prediction.n_observations == 41 and switched.prediction.chosen is not None
    np.testing.assert_allclose(switched.prediction.mean, expected.mean)
    # Library-method parameters are kept while the baseline runs.
    session.configure(approach_decay=3.0)
    assert session.parameters["approach_decay"] == 3.0 and "approach_decay" not in session.predictor.params
    assert set(session.predictor.params) == {spec.name for spec in PARAMETERS["baseline"]}


def test_duration_change_mid_movement_keeps_phases_increasing(library):
    session = PredictionSession(library)
    stamps, values = movement()
    for stamp, sample in zip(stamps[:40], values[:40]):
        session.step(stamp, sample)
    session.configure(duration=4.0)
    outcome = session.step(stamps[40], values[40])
    assert outcome.phase == pytest.approx((stamps[40] - START) / 4.0)
    assert outcome.prediction.n_observations == 41


def test_reload_keeps_the_old_library_when_the_new_one_is_invalid(library, tmp_path):
    session = PredictionSession(library)
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"not a zip file")
    with pytest.raises(LibraryFormatError, match="corrupt.npz"):
        session.reload_library(corrupt)
    one_dof = ProMPLibrary.train({"line": [np.linspace(0.0, 1.0, 50)[:, None]] * 2}, n_basis=8)
    one_dof.save(tmp_path / "one_dof.npz")
    with pytest.raises(LibraryFormatError, match="1 DoFs"):
        PredictionSession(library, joint_names=["shoulder", "elbow"]).reload_library(tmp_path / "one_dof.npz")
    assert session.library is library
    assert session.step(START, [0.0, 0.0]).publish


def test_reload_with_a_valid_file_swaps_the_library_and_restarts(library, tmp_path):
    session = PredictionSession(library)
    session.step(START, [0.0, 0.0])
    library.save(tmp_path / "same.yaml")
    reloaded = session.reload_library(tmp_path / "same.yaml")
    assert session.library is reloaded and not session.in_movement
    assert session.step(START - 5.0, [0.0, 0.0]).started                  # reload starts afresh


def test_phase_follows_the_duration_of_a_reloaded_library(library, tmp_path):
    phase = np.linspace(0.0, 1.0, 51)
    slower = ProMPLibrary.train({"up": [np.c_[np.sin(np.pi * phase), phase]] * 2}, n_basis=8,
                                timestamps={"up": [phase * 4.0] * 2}, dof_names=["shoulder", "elbow"])
    slower.save(tmp_path / "slower.npz")
    session = PredictionSession(library)
    assert session.duration == pytest.approx(DURATION)
    session.reload_library(tmp_path / "slower.npz")
    assert session.duration == pytest.approx(4.0)
    session.step(START, [0.0, 0.0])
    assert session.step(START + 1.0, [0.1, 0.1]).phase == pytest.approx(0.25)


def test_unset_joint_names_take_the_library_joints_and_leave_extra_joints_out():
    phase = np.linspace(0, 1, 30)
    library = ProMPLibrary.train({"m": [np.stack([phase, phase ** 2], 1) for _ in range(3)]}, n_basis=6,
                                 dof_names=["elbow", "shoulder"])
    session = PredictionSession(library, start_mode="first_sample")

    def message(names, positions, stamp):
        return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=stamp, nanosec=0)),
                               name=names, position=positions)

    # The library's joints, in the library's order, with a gripper joint left out.
    _, values = session.extract(message(["gripper", "shoulder", "elbow"], [9.0, 2.0, 1.0], 1))
    np.testing.assert_array_equal(values, [1.0, 2.0])
    # Without the library's names, every joint in message order.
    _, values = session.extract(message(["a", "b"], [3.0, 4.0], 2))
    np.testing.assert_array_equal(values, [3.0, 4.0])


def test_choices_statuses_and_reasons_are_enum_members_equal_to_their_strings(library):
    session = PredictionSession(library, input_type="joint_state", method="baseline", start_mode="first_sample",
                                overrun=0.0)
    assert session.input_type is InputType.JOINT_STATE
    assert session.parameters["method"] is Method.BASELINE and session.method == "baseline"
    assert session.parameters["start_mode"] is StartMode.FIRST_SAMPLE
    session.configure(method="library")                                   # a ROS string parameter
    assert session.parameters["method"] is Method.LIBRARY
    assert session.step(START, [0.0, 0.0]).status is Status.PUBLISHED
    ended = session.step(START + 1.5 * DURATION, [0.0, 0.0])
    assert ended.ended is EndReason.OVERRUN and ended.ended == "overrun" and f"{ended.ended}" == "overrun"
    dropped = session.step(START + 2.0 * DURATION, [np.nan, 0.0])
    assert (dropped.status, dropped.reason) == (Status.DROPPED, DropReason.NON_FINITE)
    assert set(DROP_REASONS) == set(DropReason)
    assert (set(CHOICES["method"]), set(CHOICES["start_mode"])) == (set(Method), set(StartMode))
    with pytest.raises(ValueError, match="parameter 'start_mode' must be one of service, first_sample, motion, "
                                         "got 'never'"):
        session.configure(start_mode="never")
    with pytest.raises(ValueError, match="parameter 'method' must be one of library, baseline, got \\['library'\\]"):
        session.configure(method=["library"])
