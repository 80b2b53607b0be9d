"""PredictionSession: the node's behaviour without ROS."""

from types import SimpleNamespace

import numpy as np
import pytest

from promp_predictor_ros import session as session_module
from promp_predictor_ros.core import PARAMETERS, LibraryFormatError, Method, ProMPLibrary, make_predictor
from promp_predictor_ros.core.timing import TIMING_NAMES, TIMING_PARAMETERS, make_timed_predictor
from promp_predictor_ros.node_interface import InputType
from promp_predictor_ros.session import (
    CHOICES,
    DROP_REASONS,
    NUMERIC_DEFAULTS,
    NUMERIC_PARAMETERS,
    STAMP_RESYNC_SAMPLES,
    START_LOOKBACK,
    DropReason,
    EndReason,
    PredictionSession,
    SampleError,
    StartMode,
    Status,
    joint_positions,
    message_stamp,
    named_dofs,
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


@pytest.mark.parametrize("method", ["library", "baseline"])
def test_predictions_equal_the_core_with_live_timing_fed_directly(library, method):
    session = PredictionSession(library, method=method)
    core = make_timed_predictor(method, library, calibration=True)        # the session calibrates by default
    stamps, values = movement(rate=20.0, start=START)
    stamps = START + (stamps - START) * 1.3                               # 30 % slower than the library
    for stamp, sample in zip(stamps, values):
        outcome = session.step(stamp, sample)
        expected = core.observe(stamp - START, sample)
        assert outcome.publish and outcome.phase == expected.observed_phase
        np.testing.assert_array_equal(outcome.prediction.mean, expected.mean)
        np.testing.assert_array_equal(outcome.prediction.variance, expected.variance)
        np.testing.assert_array_equal(outcome.prediction.time, expected.time)
        assert (outcome.prediction.duration, outcome.prediction.duration_std) == (expected.duration,
                                                                                  expected.duration_std)
        assert session.duration == 1.0 / expected.phase_rate
    assert session.counts["processed"] == session.counts["published"] == len(stamps)
    assert expected.duration == pytest.approx(1.3 * DURATION, rel=0.1)    # estimated, not the library's 2 s
    assert session.predictor.predictor.params["calibration"]               # the layer is over the calibrated one


def test_a_fixed_duration_feeds_the_known_phase_as_before(library):
    session = PredictionSession(library, duration=DURATION)
    core = make_predictor("library", library, calibration=True)
    stamps, values = movement()
    for stamp, sample in zip(stamps, values):
        outcome = session.step(stamp, sample)
        expected = core.update((stamp - START) / DURATION, sample)
        np.testing.assert_array_equal(outcome.prediction.mean, expected.mean)
        np.testing.assert_array_equal(outcome.prediction.variance, expected.variance)
        np.testing.assert_allclose(outcome.prediction.time, (expected.phase - 0.0) * DURATION, atol=1e-12)
    assert outcome.prediction.duration_std == 0.0 and session.duration == DURATION


def test_phase_uses_the_fixed_duration_or_the_estimate(library):
    session = PredictionSession(library, duration=4.0)
    session.step(START, [0.0, 0.0])
    assert session.step(START + 0.5, [0.1, 0.1]).phase == pytest.approx(0.125)
    session = PredictionSession(library)
    assert session.duration == pytest.approx(DURATION)                    # before a movement: the library's
    session.step(START, [0.0, 0.0])
    outcome = session.step(START + 0.5, [0.1, 0.1])
    assert outcome.phase == pytest.approx(0.5 / outcome.prediction.duration) == pytest.approx(0.5 / session.duration)


def test_timing_parameters_are_the_cores_with_its_ranges_and_defaults():
    for spec in TIMING_PARAMETERS:
        assert NUMERIC_PARAMETERS[spec.name] is spec and NUMERIC_DEFAULTS[spec.name] == spec.default


@pytest.mark.parametrize("changes, message", [
    ({"speed_min": 2.0}, "parameter 'speed_min' must be in [0.05, 1], got 2.0"),
    ({"speed_max": 0.5}, "parameter 'speed_max' must be in [1, 20], got 0.5"),
    ({"speed_candidates": 2.5}, "parameter 'speed_candidates' must be an integer in [3, 201], got 2.5"),
    ({"speed_prior_std": 0.0}, "parameter 'speed_prior_std' must be in [0.001, 10], got 0.0"),
    ({"timing_noise": -1.0}, "parameter 'timing_noise' must be in [0.0001, 10], got -1.0"),
    ({"timing_evidence": "many"}, "parameter 'timing_evidence' must be a number in [0.1, 100000], got 'many'"),
    ({"timing_interval": 0.5}, "parameter 'timing_interval' must be in [0, 0.1], got 0.5"),
    ({"duration": -1.0}, "parameter 'duration' must be in [0, 86400], got -1.0"),
    ({"speed_min": 1.0, "speed_max": 1.0}, "parameter 'speed_min' (1) must be below 'speed_max' (1)"),
    ({"duration": 1e-300}, "parameter 'duration' (1e-300) must be 0 (estimate it) or at least 0.001 s, the "
                           "shortest duration a library holds"),
])
def test_bad_timing_parameters_are_refused_naming_the_range_and_nothing_changes(library, changes, message):
    session = PredictionSession(library)
    before, predictor = dict(session.parameters), session.predictor
    with pytest.raises(ValueError) as error:
        session.configure(**changes)
    assert str(error.value) == message
    assert session.parameters == before and session.predictor is predictor
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        PredictionSession(library, **changes)


@pytest.mark.parametrize("name, value", [("speed_prior_std", 0.3), ("speed_min", 0.7), ("speed_candidates", 9),
                                         ("timing_evidence", 5.0), ("duration", 3.0)])
def test_a_timing_parameter_change_mid_movement_feeds_the_movement_again(library, name, value):
    session = PredictionSession(library)
    stamps, values = movement()
    for stamp, sample in zip(stamps[:40], values[:40]):
        session.step(stamp, sample)
    session.configure(**{name: value})
    outcome = session.step(stamps[40], values[40])
    core = make_timed_predictor("library", library, calibration=True, **{name: value})
    for stamp, sample in zip(stamps[:41], values[:41]):
        expected = core.observe(stamp - START, sample)
    assert session.predictor.timing[name] == value
    assert outcome.prediction.n_observations == 41
    np.testing.assert_array_equal(outcome.prediction.mean, expected.mean)
    assert outcome.prediction.duration == expected.duration


def test_a_slow_movement_ends_by_overrun_at_its_estimated_duration(library):
    stamps, values = movement(rate=25.0)
    slow = START + (stamps - START) * 1.6                                 # 3.2 s: past 1 + overrun of the 2 s
    rest = slow[-1] + np.arange(1, 40) / 25.0
    fixed = PredictionSession(library, duration=DURATION, overrun=0.2)
    estimated = PredictionSession(library, overrun=0.2)
    for session in (fixed, estimated):
        outcomes = [session.step(stamp, sample) for stamp, sample in zip(slow, values)]
        ended = [(stamp, o.ended) for stamp, o in zip(slow, outcomes) if o.ended]
        outcomes = [session.step(stamp, values[-1]) for stamp in rest]
        ended += [(stamp, o.ended) for stamp, o in zip(rest, outcomes) if o.ended]
        session.ends = ended
    assert fixed.ends[0][1] == "overrun" and fixed.ends[0][0] - START == pytest.approx(1.2 * DURATION, abs=0.05)
    (stamp, reason), = estimated.ends
    assert reason == "overrun" and stamp - START > slow[-1] - START
    assert stamp - START == pytest.approx(1.2 * estimated.predictor.estimator.estimate()[0], abs=0.05)


def test_service_mode_ends_at_overrun_and_waits_for_reset(library):
    session = PredictionSession(library, start_mode="service", overrun=0.1, duration=DURATION)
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
    session = PredictionSession(library, start_mode="first_sample", overrun=0.0, duration=DURATION)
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


def rising_start(rest=20, moving=30, rate=RATE, gain=0.5):
    """Stamps and values of a rest at [0, 0], then a motion whose speed rises from 0 (y = gain (t - t0)^3 in both
    DoFs from t0, the last rest sample); and t0."""
    stamps = START + np.arange(rest + moving) / rate
    start = stamps[rest - 1]
    offset = gain * np.maximum(stamps - start, 0.0) ** 3
    return stamps, np.c_[offset, offset], start


@pytest.mark.parametrize("backdate", [True, False])
def test_a_motion_start_is_back_dated_to_where_the_speed_began_to_rise(library, backdate):
    session = PredictionSession(library, start_mode="motion", start_speed=0.05, start_backdate=backdate)
    stamps, values, true_start = rising_start()
    outcomes = [session.step(stamp, sample) for stamp, sample in zip(stamps, values)]
    first = next(k for k, o in enumerate(outcomes) if o.started)
    speeds = np.linalg.norm(np.diff(values, axis=0), axis=1) * RATE               # speeds[k]: into sample k + 1
    assert speeds[first - 1] > 0.05 >= speeds[first - 2]                         # detected where it passes 0.05
    last_rest = stamps[first - 1]
    assert true_start < last_rest - 0.1                                          # the detection lags by > 0.1 s
    assert session.movement_start == (true_start if backdate else last_rest)
    core = make_timed_predictor("library", library, calibration=True)
    fed = stamps >= session.movement_start
    for stamp, sample in zip(stamps[fed][:first + 1 - np.argmax(fed)], values[fed]):
        expected = core.observe(stamp - session.movement_start, sample)
    assert outcomes[first].prediction.n_observations == expected.n_observations
    np.testing.assert_array_equal(outcomes[first].prediction.mean, expected.mean)
    assert session.counts["idle"] == first and session.counts["processed"] == len(stamps) - first


def test_the_back_dating_stops_at_the_noise_and_at_start_lookback_samples(library):
    rng = np.random.default_rng(3)
    stamps, values, true_start = rising_start()
    noisy = values + np.where(stamps[:, None] <= true_start, rng.normal(0.0, 1e-4, values.shape), 0.0)
    session = PredictionSession(library, start_mode="motion", start_speed=0.05)
    outcomes = [session.step(stamp, sample) for stamp, sample in zip(stamps, noisy)]
    first = next(k for k, o in enumerate(outcomes) if o.started)
    speeds = np.linalg.norm(np.diff(noisy, axis=0), axis=1)                      # speeds[k]: into sample k + 1
    k = int(np.searchsorted(stamps, session.movement_start))
    # The first steps of the rise (4e-6, 3e-5, 8e-5 in 20 ms) are within the noise (1e-4): the start is where
    # the noise last dipped, a few samples after the true start and well before the detection.
    assert stamps[k] - true_start <= 3 / RATE and stamps[first - 1] - stamps[k] >= 5 / RATE
    assert speeds[k - 2] >= speeds[k - 1] and np.all(np.diff(speeds[k - 1:first]) > 0)
    # A rise slower than start_speed for longer than START_LOOKBACK samples: back START_LOOKBACK - 1 at most.
    n = START_LOOKBACK + 200
    slow = START + np.arange(n + 5) / 1000.0
    ramp = 3e-8 * np.arange(n + 5) ** 2 / 2 + np.r_[np.zeros(n), 0.01 * np.arange(1, 6)]
    session = PredictionSession(library, start_mode="motion", start_speed=0.05)
    outcomes = [session.step(stamp, [y, 0.0]) for stamp, y in zip(slow, ramp)]
    first = next(k for k, o in enumerate(outcomes) if o.started)
    assert session.movement_start == slow[first - 1 - (START_LOOKBACK - 1)]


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
    expected = make_timed_predictor("library", library, calibration=True).observe(0.0, [0.2, 0.1])  # elbow, shoulder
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
    baseline = make_timed_predictor("baseline", library, **session.predictor_parameters())
    for stamp, sample in zip(stamps[:41], values[:41]):
        expected = baseline.observe(stamp - START, sample)
    assert switched.prediction.n_observations == 41 and switched.prediction.chosen is not None
    np.testing.assert_allclose(switched.prediction.mean, expected.mean)
    # Library-method parameters are kept while the baseline runs.
    session.configure(approach_decay=3.0)
    assert session.parameters["approach_decay"] == 3.0 and "approach_decay" not in session.predictor.params
    assert set(session.predictor.params) == {*(spec.name for spec in PARAMETERS["baseline"]), *TIMING_NAMES}


def test_a_rebuild_that_cannot_catch_up_in_time_is_refused_and_the_movement_goes_on(library, monkeypatch):
    """The baseline's catch-up grows with the movement (400 samples: 4.8 s, the node's samples waiting): past
    REBUILD_SECONDS the change is refused, as one whose rebuilt predictor fails."""
    monkeypatch.setattr(session_module, "REBUILD_SECONDS", 0.0)
    session = PredictionSession(library)
    stamps, values = movement()
    for stamp, sample in zip(stamps[:40], values[:40]):
        session.step(stamp, sample)
    before, predictor = dict(session.parameters), session.predictor
    with pytest.raises(ValueError, match=r"took more than 0 s to catch up with the movement under way \(1 of its "
                                         r"40 samples fed\); change it after ~/reset"):
        session.configure(method="baseline")
    assert session.parameters == before and session.predictor is predictor
    assert session.step(stamps[40], values[40]).status == Status.PUBLISHED and session.method == "library"
    session.reset()
    session.configure(method="baseline")                                  # nothing to catch up with
    assert session.method == "baseline"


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
        session.prepare_library(corrupt)
    one_dof = ProMPLibrary.train({"line": [np.linspace(0.0, 1.0, 50)[:, None]] * 2}, n_basis=8)
    one_dof.save(tmp_path / "one_dof.npz")
    with pytest.raises(LibraryFormatError, match="1 DoFs"):
        PredictionSession(library, joint_names=["shoulder", "elbow"]).prepare_library(tmp_path / "one_dof.npz")
    assert session.library is library
    assert session.step(START, [0.0, 0.0]).publish


def test_reload_with_a_valid_file_swaps_the_library_and_restarts(library, tmp_path):
    session = PredictionSession(library)
    session.step(START, [0.0, 0.0])
    library.save(tmp_path / "same.yaml")
    reloaded = session.use_library(session.prepare_library(tmp_path / "same.yaml"))
    assert session.library is reloaded and not session.in_movement
    assert session.step(START - 5.0, [0.0, 0.0]).started                  # reload starts afresh


def test_phase_follows_the_duration_of_a_reloaded_library(library, tmp_path):
    phase = np.linspace(0.0, 1.0, 51)
    slower = ProMPLibrary.train({"up": [np.c_[np.sin(np.pi * phase), phase]] * 2}, n_basis=8,
                                timestamps={"up": [phase * 4.0] * 2}, dof_names=["shoulder", "elbow"])
    slower.save(tmp_path / "slower.npz")
    session = PredictionSession(library)
    assert session.duration == pytest.approx(DURATION)
    session.use_library(session.prepare_library(tmp_path / "slower.npz"))
    assert session.duration == pytest.approx(4.0)
    assert session.step(START, [0.0, 0.0]).prediction.duration == pytest.approx(4.0)     # the new library's prior


def _message(names, positions, stamp, nanosec=0):
    return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=stamp, nanosec=nanosec)),
                           name=names, position=positions)


def test_unset_joint_names_take_the_library_joints_and_leave_extra_joints_out():
    phase = np.linspace(0, 1, 30)
    library = ProMPLibrary.train({"m": [np.stack([phase, phase ** 2], 1) for _ in range(3)]}, n_basis=6,
                                 dof_names=["elbow", "shoulder"])
    session = PredictionSession(library, start_mode="first_sample")
    assert session.selected_joints == ("elbow", "shoulder")
    # The library's joints, in the library's order, with a gripper joint left out.
    _, values = session.extract(_message(["gripper", "shoulder", "elbow"], [9.0, 2.0, 1.0], 1))
    np.testing.assert_array_equal(values, [1.0, 2.0])


def test_a_library_with_named_dofs_needs_those_joints_once_each():
    phase = np.linspace(0, 1, 30)
    library = ProMPLibrary.train({"m": [np.stack([phase, phase ** 2], 1) for _ in range(3)]}, n_basis=6,
                                 dof_names=["elbow", "shoulder"])
    session = PredictionSession(library, start_mode="first_sample")
    outcomes = [session.step_message(message) for message in (
        _message(["a", "b"], [3.0, 4.0], 1),                             # no fallback to message order
        _message(["elbow", "other"], [3.0, 4.0], 2),
        _message(["elbow", "shoulder", "elbow"], [3.0, 4.0, 5.0], 3),
        _message(["shoulder", "elbow", "gripper", "gripper"], [3.0, 4.0, 0.0, 0.0], 4),
        _message(["shoulder", "elbow"], [3.0, 4.0], 5),
    )]
    assert [o.reason for o in outcomes] == ["missing_joint", "missing_joint", "duplicate_joint", "duplicate_joint",
                                            None]
    assert "shoulder" in outcomes[1].detail and "elbow" in outcomes[2].detail
    assert outcomes[-1].publish and session.counts["processed"] == 1
    assert session.drops["missing_joint"] == 2 and session.drops["duplicate_joint"] == 2


def test_a_joint_state_of_many_repeated_or_wrong_names_is_dropped_quickly_with_a_short_account():
    """Counting each name's repeats with list.count was quadratic: 20000 names held the node 8 s, and the account
    listed them all (69 kB per warning)."""
    names = [f"j{i % 100_000}" for i in range(200_000)]
    with pytest.raises(SampleError) as raised:
        joint_positions(names, [0.0] * len(names), ("shoulder",))
    assert raised.value.reason == DropReason.DUPLICATE_JOINT
    assert raised.value.detail == ("JointState names more than once: j0, j1, j10, j100, j1000, j10000, j10001, "
                                   "j10002, j10003, j10004 and 99990 more")
    with pytest.raises(SampleError) as raised:
        joint_positions(names[:100_000], [0.0] * 100_000, ("shoulder", "elbow"))
    assert raised.value.reason == DropReason.MISSING_JOINT
    assert raised.value.detail == ("JointState lacks joint(s) shoulder, elbow (has j0, j1, j2, j3, j4, j5, j6, j7, "
                                   "j8, j9 and 99990 more)")


def test_a_library_without_dof_names_takes_every_joint_in_message_order():
    phase = np.linspace(0, 1, 30)
    library = ProMPLibrary.train({"m": [np.stack([phase, phase ** 2], 1) for _ in range(3)]}, n_basis=6)
    assert library.dof_names == ("dof0", "dof1") and named_dofs(library) == ()
    session = PredictionSession(library)
    assert session.selected_joints == ()
    _, values = session.extract(_message(["a", "b"], [3.0, 4.0], 2))
    np.testing.assert_array_equal(values, [3.0, 4.0])
    assert session.step_message(_message(["a", "a"], [3.0, 4.0], 3)).reason == "duplicate_joint"
    assert session.step_message(_message(["a", "b", "c"], [3.0, 4.0, 5.0], 4)).reason == "dof_mismatch"
    # With joint_names, those joints whatever the library's names.
    session = PredictionSession(library, joint_names=["b", "a"])
    _, values = session.extract(_message(["a", "b", "c"], [3.0, 4.0, 5.0], 2))
    np.testing.assert_array_equal(values, [4.0, 3.0])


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


# ---------------------------------------------------------------------- stamps
def test_a_stamp_with_nanosec_of_a_second_or_more_is_invalid(library):
    session = PredictionSession(library)
    good = session.step_message(joint_state(START, ["shoulder", "elbow"], [0.0, 0.0]))
    bad = session.step_message(_message(["shoulder", "elbow"], [0.0, 0.0], int(START), nanosec=4294967295))
    assert good.publish and (bad.status, bad.reason) == ("dropped", "invalid_stamp")
    assert "4294967295" in bad.detail
    assert session.step_message(joint_state(START + 0.02, ["shoulder", "elbow"], [0.0, 0.0])).publish
    assert session.drops["invalid_stamp"] == 1 and session.counts["received"] == 3
    assert message_stamp(SimpleNamespace(sec=3, nanosec=999_999_999)) == pytest.approx(4.0)


def test_a_stamp_far_ahead_is_dropped_without_blocking_the_stream(library):
    session = PredictionSession(library, max_stamp_jump=1.0)
    reference = PredictionSession(library, max_stamp_jump=1.0)
    stamps, values = movement(n=20)
    expected = [reference.step(stamp, sample) for stamp, sample in zip(stamps, values)]
    outcomes = []
    for k, (stamp, sample) in enumerate(zip(stamps, values)):
        if k in (5, 12):
            jumped = session.step(stamp + 1e6 * k, sample)                 # far in the future
            assert (jumped.status, jumped.reason) == ("dropped", "stamp_jump") and "max_stamp_jump 1" in jumped.detail
        outcomes.append(session.step(stamp, sample))
    assert session.drops["stamp_jump"] == 2 and session.counts["movements"] == 1
    for outcome, reference_outcome in zip(outcomes, expected, strict=True):
        np.testing.assert_array_equal(outcome.prediction.mean, reference_outcome.prediction.mean)


def test_a_stream_that_moves_on_to_a_new_clock_is_followed_after_a_few_samples(library):
    session = PredictionSession(library, start_mode="first_sample", max_stamp_jump=1.0)
    stamps, values = movement(n=10)
    for stamp, sample in zip(stamps, values):
        session.step(stamp, sample)
    later = stamps + 100.0                                                # a pause, or a publisher on a new clock
    outcomes = [session.step(stamp, sample) for stamp, sample in zip(later, values)]
    dropped = outcomes[:STAMP_RESYNC_SAMPLES - 1]
    assert [o.reason for o in dropped] == ["stamp_jump"] * (STAMP_RESYNC_SAMPLES - 1)
    resynced = outcomes[STAMP_RESYNC_SAMPLES - 1]
    assert resynced.ended == "clock_jump" and resynced.started and resynced.phase == 0.0
    assert session.movement_start == later[STAMP_RESYNC_SAMPLES - 1]
    assert all(o.publish for o in outcomes[STAMP_RESYNC_SAMPLES:])
    # Back to the old clock (a bag replayed again): not increasing, then followed the same way.
    outcomes = [session.step(stamp, sample) for stamp, sample in zip(stamps, values)]
    assert [o.reason for o in outcomes[:STAMP_RESYNC_SAMPLES - 1]] == ["stamp_not_increasing"] * (
        STAMP_RESYNC_SAMPLES - 1)
    assert outcomes[STAMP_RESYNC_SAMPLES - 1].started
    assert session.counts["movements"] == 3


def test_a_far_future_first_sample_does_not_capture_the_stream(library):
    session = PredictionSession(library)
    assert session.step(2.0**31, [0.0, 0.0]).started                     # junk starts the movement
    stamps, values = movement(n=20)
    outcomes = [session.step(stamp, sample) for stamp, sample in zip(stamps, values)]
    assert [o.reason for o in outcomes[:STAMP_RESYNC_SAMPLES - 1]] == ["stamp_not_increasing"] * (
        STAMP_RESYNC_SAMPLES - 1)
    assert outcomes[STAMP_RESYNC_SAMPLES - 1].started                    # service mode: as after ~/reset
    assert all(o.publish for o in outcomes[STAMP_RESYNC_SAMPLES - 1:])


def test_off_clock_samples_that_do_not_follow_each_other_never_take_over(library):
    session = PredictionSession(library, max_stamp_jump=1.0)
    stamps, values = movement(n=60)
    rng = np.random.default_rng(0)
    session.step(stamps[0], values[0])
    for stamp, sample in zip(stamps[1:], values[1:]):
        for _ in range(STAMP_RESYNC_SAMPLES):                             # junk bursts at random far stamps
            session.step(stamp + rng.uniform(10.0, 1e9) * rng.choice([-1, 1]), sample)
        assert session.step(stamp, sample).publish
    assert session.counts["movements"] == 1


def test_max_stamp_jump_must_be_positive(library):
    with pytest.raises(ValueError, match="max_stamp_jump"):
        PredictionSession(library, max_stamp_jump=0.0)


# ------------------------------------------------------------ predictor failures
def _fail_once(session, monkeypatch, error):
    """Make the session's predictor raise ``error`` at its next observation (once)."""
    predictor = session.predictor
    real = predictor.observe

    def observe(t, y):
        monkeypatch.setattr(predictor, "observe", real)
        raise error

    monkeypatch.setattr(predictor, "observe", observe)


def test_a_sample_the_predictor_refuses_is_dropped_and_changes_nothing(library, monkeypatch):
    session, reference = PredictionSession(library), PredictionSession(library)
    stamps, values = movement(n=30)
    for k, (stamp, sample) in enumerate(zip(stamps, values)):
        if k == 10:
            _fail_once(session, monkeypatch, ValueError("observation is beyond max_deviation"))
            refused = session.step(stamp, sample)
            assert (refused.status, refused.reason) == ("dropped", "out_of_range") and refused.ended is None
            assert "max_deviation" in refused.detail
            continue
        outcome, expected = session.step(stamp, sample), reference.step(stamp, sample)
        np.testing.assert_array_equal(outcome.prediction.mean, expected.prediction.mean)
    assert session.drops["out_of_range"] == 1 and session.counts["movements"] == 1
    assert session.counts["processed"] == 29


@pytest.mark.parametrize("error", [np.linalg.LinAlgError("the innovation matrix is not positive definite"),
                                   FloatingPointError("overflow"), ArithmeticError("bad"), RuntimeError("broken")])
def test_a_predictor_failure_drops_the_sample_and_resets_the_movement(library, monkeypatch, error):
    session = PredictionSession(library)
    stamps, values = movement(n=30)
    for stamp, sample in zip(stamps[:10], values[:10]):
        session.step(stamp, sample)
    _fail_once(session, monkeypatch, error)
    failed = session.step(stamps[10], values[10])
    assert (failed.status, failed.reason, failed.ended) == ("dropped", "predictor_error", "predictor_error")
    assert type(error).__name__ in failed.detail and not session.in_movement
    # Service mode: the next sample starts a new movement, as after ~/reset, and predicts as a fresh session.
    fresh = PredictionSession(library)
    for stamp, sample in zip(stamps[11:], values[11:]):
        outcome, expected = session.step(stamp, sample), fresh.step(stamp, sample)
        np.testing.assert_array_equal(outcome.prediction.mean, expected.prediction.mean)
    assert session.counts["movements"] == 2 and session.drops["predictor_error"] == 1


def test_a_non_finite_prediction_is_a_predictor_error(library, monkeypatch):
    session = PredictionSession(library)
    session.step(START, [0.0, 0.0])
    real = session.predictor.observe

    def observe(t, y):
        prediction = real(t, y)
        prediction.mean[3, 1] = np.nan
        return prediction

    monkeypatch.setattr(session.predictor, "observe", observe)
    failed = session.step(START + 0.02, [0.01, 0.01])
    assert failed.reason == "predictor_error" and "not finite" in failed.detail


@pytest.mark.parametrize("start_mode", ["service", "first_sample", "motion"])
def test_a_refused_first_sample_starts_no_movement(library, monkeypatch, start_mode):
    session = PredictionSession(library, start_mode=start_mode)
    stamps, values = movement(n=30)
    if start_mode == "motion":                                             # rest before the motion
        session.step(START - 0.2, values[0])
        session.step(START - 0.1, values[0])
    _fail_once(session, monkeypatch, ValueError("refused"))
    refused = session.step(stamps[1], values[1] + 0.5)
    assert refused.reason == "out_of_range" and not session.in_movement and session.counts["movements"] == 0
    assert session.step(stamps[2], values[2] + 0.5).started
    assert session.counts["movements"] == 1


def test_finite_extreme_samples_never_raise_and_leave_the_session_predicting(library, each_kernel):
    session = PredictionSession(library, start_mode="first_sample")
    assert session.predictor.kernel == each_kernel
    stamps, values = movement(n=60)
    for k, (stamp, sample) in enumerate(zip(stamps, values)):
        if k % 10 == 5:
            for extreme in ([1e300, 1e300], [-1e300, 1e300], [1e9, -1e9], [1e-300, 0.0]):
                outcome = session.step(stamp, extreme)
                assert outcome.status in ("dropped", "published")
                assert outcome.prediction is None or np.isfinite(outcome.prediction.mean).all()
                stamp += 1e-4
            continue
        outcome = session.step(stamp + 1e-3, sample)
        assert outcome.status == "published" and np.isfinite(outcome.prediction.mean).all()
        assert np.isfinite(outcome.prediction.variance).all()


def test_a_predictor_that_fails_on_the_library_start_is_refused(library, monkeypatch):
    from promp_predictor_ros.core import predictors

    def failing(self, phase, y, time_prior=None):
        raise FloatingPointError("overflow")

    monkeypatch.setattr(predictors.LibraryPredictor, "update", failing)
    monkeypatch.setattr(predictors.LibraryPredictor, "update_phases", failing)     # what the timing layer feeds
    with pytest.raises(ValueError, match="fails on the library's start: FloatingPointError: overflow"):
        PredictionSession(library)


def test_a_method_switch_the_movement_cannot_take_is_refused_and_changes_nothing(library, monkeypatch):
    from promp_predictor_ros.core import predictors

    session = PredictionSession(library)
    stamps, values = movement(n=10)
    for stamp, sample in zip(stamps, values):
        session.step(stamp, sample)
    before, predictor = dict(session.parameters), session.predictor

    def failing(self, phase, y):
        raise np.linalg.LinAlgError("singular")

    monkeypatch.setattr(predictors.BaselinePredictor, "update", failing)
    with pytest.raises(ValueError, match="sample 1 of the movement under way .*LinAlgError: singular"):
        session.configure(method="baseline")
    assert session.parameters == before and session.predictor is predictor and session.in_movement


# ------------------------------------------------------------------- reloading
def test_a_library_is_prepared_without_touching_the_session_and_swapped_in_whole(library, tmp_path):
    session = PredictionSession(library)
    stamps, values = movement(n=20)
    for stamp, sample in zip(stamps[:10], values[:10]):
        session.step(stamp, sample)
    library.save(tmp_path / "again.npz")
    counts, predictor = dict(session.counts), session.predictor
    prepared = session.prepare_library(tmp_path / "again.npz")
    assert session.library is library and session.predictor is predictor and session.counts == counts
    assert session.step(stamps[10], values[10]).prediction.n_observations == 11     # the movement goes on
    session.configure(horizon=17)                                         # changed after preparing: rebuilt
    session.use_library(prepared)
    assert session.library is prepared.library and not session.in_movement
    assert session.predictor.params["horizon"] == 17
    assert session.step(stamps[12], values[12]).prediction.mean.shape == (17, 2)


def test_every_hostile_library_file_is_refused_on_reload_in_one_line(library, tmp_path):
    from hostile_libraries import build_corpus

    session = PredictionSession(library)
    for hostile in build_corpus(tmp_path):
        with pytest.raises(LibraryFormatError) as error:
            session.prepare_library(hostile.path)
        message = str(error.value)
        assert "\n" not in message and hostile.path.name in message and hostile.expected in message, hostile.name
    assert session.library is library and session.step(START, [0.0, 0.0]).publish
