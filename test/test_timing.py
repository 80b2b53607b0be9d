"""Live timing: the duration estimates, observe(t, y), the prediction in time and its evaluation."""

import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp

from promp_predictor_ros.core import LibraryFormatError, ProMPLibrary, make_predictor
from promp_predictor_ros.core.evaluation import evaluate_trajectory
from promp_predictor_ros.core.library_method import KERNELS, Kernel
from promp_predictor_ros.core.metrics import gaussian_crps
from promp_predictor_ros.core.promp import train_promp
from promp_predictor_ros.core.speed_bank import BANK_STEPS, SpeedBank, new_state
from promp_predictor_ros.core.timed_evaluation import evaluate_in_time, score_in_time
from promp_predictor_ros.core.timing import (
    SpeedGrid,
    TimedPredictor,
    make_timed_predictor,
    validate_timing_parameters,
)

DURATIONS = {"reach": 2.0, "wave": 3.0, "lift": 2.5}
KERNEL_NAMES = [str(kernel) for kernel in KERNELS]


def shape(name, phase, n_dofs):
    """A smooth noise-free primitive shape, (T, D)."""
    z = np.asarray(phase, dtype=float)[:, None]
    d = np.arange(n_dofs)[None, :]
    if name == "reach":
        return (1 + 0.3 * d) * (10 * z ** 3 - 15 * z ** 4 + 6 * z ** 5) + 0.1 * d
    if name == "wave":
        return 0.5 * np.sin(2 * np.pi * (1 + 0.5 * d) * z) * np.sin(np.pi * z)
    return np.exp(-0.5 * ((z - 0.4 - 0.1 * d) / 0.15) ** 2) - 0.3 * z


def make_library(n_dofs=2, n_demos=6, seed=0, names=("reach", "wave", "lift"), n_basis=20):
    """Demos of each primitive, varied in gain and offset, lasting its duration +-10 %."""
    rng = np.random.default_rng(seed)
    demos, stamps = {}, {}
    for name in names:
        demos[name], stamps[name] = [], []
        for _ in range(n_demos):
            duration = DURATIONS[name] * rng.uniform(0.9, 1.1)
            t = np.linspace(0.0, duration, 120)
            demos[name].append(shape(name, t / duration, n_dofs) * rng.uniform(0.95, 1.05) + rng.normal(0, 0.01))
            stamps[name].append(t)
    return ProMPLibrary.train(demos, n_basis=n_basis, timestamps=stamps)


@pytest.fixture(scope="module")
def library():
    return make_library()


def replay(library, name, speed, rate=100.0):
    """The primitive's mean trajectory at ``speed`` x its mean duration: stamps (T,) and values (T, D)."""
    primitive = library[name]
    duration = primitive.duration / speed
    times = np.arange(0.0, duration + 0.5 / rate, 1.0 / rate)
    mean, _ = primitive.trajectory(library.basis, np.minimum(times / duration, 1.0))
    return times, mean, duration


# ------------------------------------------------------------ the time model in the library
def test_primitive_duration_std_from_stamps_else_zero():
    basis = ProMPLibrary.train({"p": [np.zeros(10)]}, n_basis=5).basis
    demos = [np.sin(np.linspace(0, 3, 30))] * 3
    stamps = [np.linspace(0, d, 30) for d in (2.0, 2.5, 3.0)]
    primitive = train_promp("p", demos, basis, timestamps=stamps)
    assert primitive.duration == pytest.approx(2.5) and primitive.duration_std == pytest.approx(0.5)
    assert train_promp("p", demos, basis).duration_std == 0.0
    assert train_promp("p", demos[:1], basis, timestamps=stamps[:1]).duration_std == 0.0


@pytest.mark.parametrize("suffix", [".npz", ".yaml"])
def test_duration_std_round_trips_through_both_formats(library, tmp_path, suffix):
    path = library.save(tmp_path / f"lib{suffix}")
    loaded = ProMPLibrary.load(path)
    np.testing.assert_array_equal(loaded.durations()[1], library.durations()[1])
    assert np.all(library.durations()[1] > 0)


def test_a_version_1_library_still_loads_with_std_zero(library, tmp_path):
    content = {k: np.asarray(v) for k, v in library.to_dict().items() if k != "duration_stds"}
    content["format_version"] = np.asarray(1)
    np.savez(tmp_path / "old.npz", **content)
    old = ProMPLibrary.load(tmp_path / "old.npz")
    np.testing.assert_array_equal(old.durations()[1], 0.0)
    np.testing.assert_array_equal(old.durations()[0], library.durations()[0])

    library.save(tmp_path / "lib.yaml")
    document = yaml.safe_load((tmp_path / "lib.yaml").read_text())
    document["format_version"] = 1
    for entry in document["primitives"]:
        del entry["duration_std"]
    (tmp_path / "old.yaml").write_text(yaml.safe_dump(document))
    np.testing.assert_array_equal(ProMPLibrary.load(tmp_path / "old.yaml").durations()[1], 0.0)


def test_version_2_needs_the_stds_and_they_must_not_be_negative(library, tmp_path):
    content = {k: np.asarray(v) for k, v in library.to_dict().items() if k != "duration_stds"}
    np.savez(tmp_path / "missing.npz", **content)
    with pytest.raises(LibraryFormatError, match="missing.npz: field 'duration_stds': missing"):
        ProMPLibrary.load(tmp_path / "missing.npz")
    content["duration_stds"] = -np.ones(len(library))
    np.savez(tmp_path / "negative.npz", **content)
    with pytest.raises(LibraryFormatError, match="field 'duration_stds'"):
        ProMPLibrary.load(tmp_path / "negative.npz")


# ------------------------------------------------------------ the library method's estimate
@pytest.mark.parametrize("kernel", KERNEL_NAMES)
@pytest.mark.parametrize("speed", [0.6, 1.5])
@pytest.mark.parametrize("name", ["reach", "wave", "lift"])
@pytest.mark.parametrize("memory", [0.0, None])
def test_bank_recovers_the_speed_of_a_replayed_primitive(library, kernel, speed, name, memory):
    """Within 7 % by half the movement, 3 % by three quarters, 5 % with the default ``timing_memory`` (the
    reach, a smooth step, is the hardest: early on a faster step looks like a slower one of larger amplitude,
    and its flat end, which the memory weighs most, says little of the speed)."""
    params = validate_timing_parameters({} if memory is None else {"timing_memory": memory})
    bank = SpeedBank(library, params, kernel=kernel)
    times, values, duration = replay(library, name, speed)
    checks = {len(times) // 2: 0.07, 3 * len(times) // 4: 0.03 if memory == 0 else 0.05}
    for k in range(max(checks) + 1):
        bank.observe(times[k], values[k])
        if k in checks:
            estimate, std, estimated_speed = bank.estimate()
            assert estimate == pytest.approx(duration, rel=checks[k])
            assert estimated_speed == pytest.approx(speed, rel=checks[k])
            assert library.names[int(np.argmax(bank.primitive_weights()))] == name
            assert bank.primitive_durations()[library.names.index(name)] == pytest.approx(duration, rel=checks[k])
            assert 0 < std < 0.2 * duration


@pytest.mark.parametrize("name", ["reach", "wave", "lift"])
def test_at_its_mean_speed_a_primitive_predicts_as_with_the_known_phase(library, name):
    times, values, duration = replay(library, name, 1.0)
    timed = make_timed_predictor("library", library)
    known = make_predictor("library", library)
    scale = library.data_scale()
    for k in range(int(0.6 * len(times))):
        live = timed.observe(times[k], values[k])
        fixed = known.update(times[k] / duration, values[k])
    assert live.duration == pytest.approx(duration, rel=0.02)
    ahead = times[times > times[k]]
    live_mean, _ = live.evaluate_time(ahead)
    fixed_mean, _ = fixed.evaluate(np.minimum(ahead / duration, 1.0))
    assert np.max(np.abs(live_mean - fixed_mean) / scale) < 0.03


def test_the_two_kernels_take_the_same_bank_steps(library):
    if Kernel.COMPILED not in BANK_STEPS:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(3)
    bank = SpeedBank(library, validate_timing_parameters({}), kernel="numpy")
    state = new_state(bank.model)
    for _ in range(20):
        t, y, weight = rng.uniform(0, 6), rng.normal(size=library.n_dofs), rng.uniform(0.01, 3)
        outputs = {}
        for kernel, step in BANK_STEPS.items():
            next_state = new_state(bank.model)
            log_posterior, summary = np.empty_like(bank.log_posterior), np.empty(3 + 3 * len(library))
            step(bank.model, state, next_state, t, y, weight, log_posterior, summary)
            outputs[kernel] = (next_state, log_posterior, summary)
        (a_state, a_post, a_sum), (b_state, b_post, b_sum) = outputs.values()
        for a, b in zip(a_state, b_state):
            np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(b_post, a_post, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(b_sum, a_sum, rtol=1e-9, atol=1e-12)
        # the primitives' log posteriors, log sum_s p(n, s) normalized over n, against scipy's logsumexp
        primitive = logsumexp(a_post, axis=1)
        np.testing.assert_allclose(a_sum[3 + 2 * len(library):], primitive - logsumexp(primitive), rtol=1e-9,
                                   atol=1e-9)
        state = a_state


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**16), n_dofs=st.integers(1, 4), speed=st.floats(0.3, 3.0),
       gain=st.floats(-3.0, 3.0), offset=st.floats(-5.0, 5.0), rate=st.sampled_from([30.0, 100.0, 1000.0]),
       speed_min=st.floats(0.2, 0.9), speed_max=st.floats(1.1, 4.0), candidates=st.integers(3, 25))
def test_properties_over_random_movements(seed, n_dofs, speed, gain, offset, rate, speed_min, speed_max, candidates):
    """Finite, the duration estimate within the speed range of the primitives, the time grid increasing."""
    library = make_library(n_dofs=n_dofs, n_demos=3, seed=seed % 7, n_basis=12)
    rng = np.random.default_rng(seed)
    predictor = make_timed_predictor("library", library, speed_min=speed_min, speed_max=speed_max,
                                     speed_candidates=candidates)
    duration = 2.5 / speed
    times = np.arange(0.0, duration * 1.2, 1.0 / rate)[:400]
    values = gain * shape("wave", np.minimum(times / duration, 1.0), n_dofs) + offset
    values += rng.normal(0, 0.05, values.shape)
    durations, _ = library.durations()
    low, high = durations.min() / speed_max, durations.max() / speed_min
    assert predictor.estimator.duration_range == pytest.approx((low, high))
    for t, y in zip(times, values):
        prediction = predictor.observe(t, y)
        estimate, std, _ = predictor.estimator.estimate()
        assert low * (1 - 1e-9) <= estimate <= high * (1 + 1e-9)
        own = predictor.estimator.primitive_durations()          # each within its own primitive's range
        assert np.all(durations / speed_max * (1 - 1e-9) <= own) and np.all(own <= durations / speed_min * (1 + 1e-9))
        assert math.isfinite(std) and std >= 0
        assert t <= prediction.duration <= max(t, high * (1 + 1e-9)) and np.all(np.isfinite(prediction.mean))
        assert np.all(np.isfinite(prediction.contributions)) and prediction.contributions.sum() == pytest.approx(1)
        assert np.all(np.isfinite(prediction.variance)) and np.all(prediction.variance > 0)
        assert np.all(np.diff(prediction.time) > 0)
    mean, variance = prediction.evaluate_time(np.linspace(0, 2 * duration, 50))
    assert np.all(np.isfinite(mean)) and np.all(variance > 0)


def test_cost_per_update_is_bounded_whatever_the_samples_seen(library):
    """Over 10,000 samples at 1 kHz: the bank's state and its number of candidates stay the same, samples are
    scored at most once per timing_interval, and the layer keeps no history of the library method's samples."""
    predictor = make_timed_predictor("library", library)
    bank = predictor.estimator
    times = np.arange(10_000) / 1000.0
    values = np.zeros((len(times), library.n_dofs))
    values[:, 0] = np.sin(times)
    sizes, scored = [], 0
    for k, (t, y) in enumerate(zip(times, values)):
        step = bank.propose(t, y)
        scored += step is not None
        predictor.observe(t, y)
        if k in (10, 9_999):
            kernel_state = sum(array.size for array in predictor.predictor.state)
            sizes.append((bank.n_hypotheses, bank.state_size, len(vars(predictor)), kernel_state,
                          predictor._phase.size))
    assert sizes[0] == sizes[1]
    assert bank.n_hypotheses == len(library) * 15 * 5
    assert scored <= times[-1] / (0.005 * library.duration) + 1


# ------------------------------------------------------------ a phase per primitive
@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_one_phase_for_every_primitive_is_the_known_phase_update(library, kernel):
    times, values, duration = replay(library, "wave", 1.3)
    by_phase, by_primitive = (make_predictor("library", library, kernel=kernel) for _ in range(2))
    for t, y in zip(times[::3], values[::3]):
        a = by_phase.update(t / duration, y)
        b = by_primitive.update_phases(np.full(len(library), t / duration), y)
        for field in ("mean", "variance", "weight_mean", "weight_covariance", "contributions", "scale", "shift"):
            np.testing.assert_array_equal(getattr(b, field), getattr(a, field), err_msg=field)
        assert b.observed_phase == a.observed_phase == t / duration


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**16), n_dofs=st.integers(1, 3), kernel=st.sampled_from(KERNEL_NAMES),
       spread=st.floats(0.0, 0.5))
def test_a_phase_per_primitive_over_random_inputs(seed, n_dofs, kernel, spread):
    """update_phases: finite, the blend's phase within the primitives' phases, the state's size fixed; a phase
    that goes back or a bad prior is refused and changes nothing."""
    library = make_library(n_dofs=n_dofs, n_demos=3, seed=seed % 5, n_basis=10)
    rng = np.random.default_rng(seed)
    predictor = make_predictor("library", library, kernel=kernel)
    factors = np.exp(rng.uniform(-spread, spread, len(library)))
    size = sum(array.size for array in predictor.state)
    phases = np.zeros(len(library))
    for k in range(60):
        phases = np.maximum(phases, k / 50.0 * factors) + rng.uniform(0, 0.01, len(library)) * (rng.uniform() < 0.5)
        y = shape("lift", [min(k / 50.0, 1.0)], n_dofs)[0] + rng.normal(0, 0.05, n_dofs)
        prediction = predictor.update_phases(phases, y, rng.normal(0, 5, len(library)))
        assert np.all(np.isfinite(prediction.mean)) and np.all(prediction.variance > 0)
        assert phases.min() - 1e-12 <= prediction.observed_phase <= phases.max() + 1e-12
        assert sum(array.size for array in predictor.state) == size
    before = predictor.state
    for bad_phases, prior, match in ((phases - 0.1, None, "went backwards"), (phases[:-1], None, "primitives"),
                                     (phases + 0.1, [np.nan] * len(library), "time_prior")):
        with pytest.raises(ValueError, match=match):
            predictor.update_phases(bad_phases, y, prior)
    for a, b in zip(before, predictor.state):
        np.testing.assert_array_equal(a, b)


# ------------------------------------------------------------ the layer
@pytest.mark.parametrize("kernel", KERNEL_NAMES)
def test_the_feed_kept_between_scored_samples_is_the_one_recomputed(library, kernel):
    """observe keeps the library method's feed (durations, time prior) until the estimate scores a sample, or
    the parameters change: the same predictions as recomputing it at every sample."""
    class Recomputing(TimedPredictor):
        def _observe_library(self, t, y, fixed):
            self._feed = None
            return super()._observe_library(t, y, fixed)

    class Counting(TimedPredictor):
        made = 0

        def _new_feed(self, step, fixed):
            self.made += 1
            return super()._new_feed(step, fixed)

    times, values, _ = replay(library, "wave", 0.8, rate=1000.0)
    kept, recomputed = (cls(make_predictor("library", library, kernel=kernel)) for cls in (Counting, Recomputing))
    for k, (t, y) in enumerate(zip(times, values)):
        if k == len(times) // 2:                        # the duration fixed mid-movement: a new feed
            for predictor in (kept, recomputed):
                predictor.configure(duration=3.0)
        a, b = kept.observe(t, y), recomputed.observe(t, y)
        for field in ("mean", "variance", "time", "contributions", "duration", "duration_std", "phase_rate", "speed"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    assert kept.made <= times[-1] / 2 / (0.005 * library.duration) + 2 < len(times) / 5


def test_fixed_duration_is_the_known_phase_mode(library):
    times, values, duration = replay(library, "wave", 0.8)
    timed = make_timed_predictor("library", library, duration=3.0)
    known = make_predictor("library", library)
    for t, y in zip(times[:200], values[:200]):
        live, fixed = timed.observe(t, y), known.update(t / 3.0, y)
    np.testing.assert_array_equal(live.mean, fixed.mean)
    assert live.duration == 3.0 and live.duration_std == 0.0
    np.testing.assert_allclose(live.time, live.phase * 3.0)
    np.testing.assert_array_equal(live.evaluate_time([1.5])[0], fixed.evaluate([0.5])[0])


def test_evaluate_time_holds_the_end_value_past_the_predicted_end(library):
    times, values, _ = replay(library, "reach", 1.0)
    predictor = make_timed_predictor("library", library)
    for t, y in zip(times[:100], values[:100]):
        prediction = predictor.observe(t, y)
    end, _ = prediction.evaluate(np.array([1.0]))
    late, _ = prediction.evaluate_time([prediction.duration, prediction.duration + 1.0, 100.0])
    np.testing.assert_allclose(late, np.repeat(end, 3, axis=0))
    assert prediction.time[-1] == pytest.approx(prediction.duration)
    np.testing.assert_allclose(prediction.phase_at(prediction.time), prediction.phase, atol=1e-12)
    with pytest.raises(ValueError, match="times must be finite and >= 0"):
        prediction.evaluate_time([-1.0])


def test_timing_uncertainty_widens_the_band_ahead_only(library):
    times, values, _ = replay(library, "wave", 1.0)
    predictor = make_timed_predictor("library", library)
    for t, y in zip(times[:60], values[:60]):
        prediction = predictor.observe(t, y)
    assert prediction.duration_std > 0
    ahead = prediction.time > prediction.observed_time
    source = prediction.source.variance
    assert np.all(prediction.variance[~ahead] == source[~ahead])
    assert np.all(prediction.variance[ahead] >= source[ahead]) and np.any(prediction.variance[ahead] > source[ahead])


def test_a_refused_sample_changes_nothing(library):
    times, values, _ = replay(library, "lift", 1.2)
    reference, predictor = make_timed_predictor("library", library), make_timed_predictor("library", library)
    for t, y in zip(times[:30], values[:30]):
        reference.observe(t, y)
        predictor.observe(t, y)
    with pytest.raises(ValueError, match="NaN"):
        predictor.observe(times[30], [np.nan] * library.n_dofs)
    with pytest.raises(ValueError, match="values"):
        predictor.observe(times[30], [0.0])
    with pytest.raises(ValueError, match="time went backwards"):
        predictor.observe(times[10], values[10])
    with pytest.raises(ValueError, match=">= 0"):
        TimedPredictor(make_predictor("library", library)).observe(-0.1, values[0])
    a, b = reference.observe(times[30], values[30]), predictor.observe(times[30], values[30])
    np.testing.assert_array_equal(a.mean, b.mean)
    assert a.duration == b.duration


def test_observe_and_update_do_not_mix_in_one_movement(library):
    predictor = make_timed_predictor("library", library)
    predictor.observe(0.0, np.zeros(library.n_dofs))
    with pytest.raises(ValueError, match="fed by observe"):
        predictor.update(0.1, np.zeros(library.n_dofs))
    predictor.reset()
    predictor.update(0.1, np.zeros(library.n_dofs))


def test_timing_parameters_are_checked(library):
    with pytest.raises(ValueError, match="speed_min"):
        make_timed_predictor("library", library, speed_min=1.0, speed_max=1.0)
    with pytest.raises(ValueError, match="unknown parameter"):
        make_timed_predictor("library", library, no_such_parameter=1.0)
    predictor = make_timed_predictor("library", library)
    with pytest.raises(ValueError, match="speed_min"):
        predictor.configure(speed_min=1.0, speed_max=1.0)
    assert predictor.params["speed_min"] == 0.5 and predictor.params["speed_max"] == 2.0   # nothing changed
    predictor.configure(speed_candidates=9, horizon=50)
    assert predictor.estimator.n_hypotheses == len(library) * 9 * 5 and predictor.params["horizon"] == 50


# ------------------------------------------------------------ the baseline: Dermy's time modulation
@pytest.mark.parametrize("speed", [0.6, 1.5])
def test_baseline_grid_finds_primitive_and_speed_of_a_replay(library, speed):
    predictor = make_timed_predictor("baseline", library)
    times, values, duration = replay(library, "reach", speed, rate=50.0)
    for t, y in zip(times[: len(times) // 2], values[: len(times) // 2]):
        prediction = predictor.observe(t, y)
    n, k = predictor.estimator.best
    assert library.names[n] == "reach" and prediction.chosen == n
    step = math.log(predictor.estimator.speeds[1] / predictor.estimator.speeds[0])
    assert abs(math.log(prediction.duration / duration)) <= step
    # the baseline's history was fed at the phases of the chosen duration
    assert prediction.observed_phase == pytest.approx(min(times[len(times) // 2 - 1] / prediction.duration, 1.0))


def test_baseline_conditions_on_a_whole_history_as_sample_by_sample(library):
    """condition_history is reset() and update() on each sample, in one call; what it refuses changes nothing."""
    rng = np.random.default_rng(5)
    times, values, duration = replay(library, "wave", 1.2, rate=40.0)
    values = values + rng.normal(0, 0.01, values.shape)
    phases = np.minimum(times / (0.9 * duration), 1.0)                # reaching phase 1 before the end
    by_sample, batch = make_predictor("baseline", library), make_predictor("baseline", library)
    batch.update(0.3, values[5])                                        # a movement under way is replaced
    for k in (1, 7, len(times)):
        by_sample.reset()
        for phase, y in zip(phases[:k], values[:k]):
            expected = by_sample.update(phase, y)
        got = batch.condition_history(phases[:k], values[:k])
        for field in ("mean", "variance", "weight_mean", "weight_covariance", "contributions"):
            np.testing.assert_allclose(getattr(got, field), getattr(expected, field), rtol=1e-9, atol=1e-12)
        assert (got.chosen, got.observed_phase, got.n_observations) == (expected.chosen, expected.observed_phase, k)
    a, b = by_sample.update(1.0, values[-1]), batch.update(1.0, values[-1])   # the history goes on alike
    np.testing.assert_allclose(b.mean, a.mean, rtol=1e-9, atol=1e-12)
    bad = values[:10].copy()
    bad[4, 0] = np.nan
    for args, match in (((phases[:10], bad), "NaN"), ((phases[9::-1], values[:10]), "backwards"),
                        ((phases[:10], values[:10, :1]), "shape"), ((phases[:0], values[:0]), "k >= 1"),
                        ((phases[:10], values[:10] + 1e5), "max_deviation")):
        with pytest.raises(ValueError, match=match):
            batch.condition_history(*args)
    np.testing.assert_array_equal(batch.update(1.0, values[-1]).mean, by_sample.update(1.0, values[-1]).mean)


def test_the_timed_baseline_refeeds_its_history_at_each_new_duration(library):
    """Fed live, the baseline's prediction is the one conditioned on every sample at the current duration."""
    times, values, _ = replay(library, "reach", 0.7, rate=20.0)
    timed = make_timed_predictor("baseline", library)
    durations = set()
    for k, (t, y) in enumerate(zip(times, values)):
        prediction = timed.observe(t, y)
        durations.add(prediction.source.observed_phase and t / prediction.source.observed_phase)
        if k % 9 == 0:
            phase_duration = timed.estimator.estimate()[0]
            direct = make_predictor("baseline", library).condition_history(
                np.minimum(times[:k + 1] / phase_duration, 1.0), values[:k + 1])
            np.testing.assert_allclose(prediction.source.mean, direct.mean, rtol=1e-9, atol=1e-12)
    assert len(durations) > 2                                          # the estimate changed on the way


def test_speed_grid_scores_from_scratch(library):
    grid = SpeedGrid(library, validate_timing_parameters({}), np.full(library.n_dofs, 1e-4))
    times, values, _ = replay(library, "wave", 1.0, rate=20.0)
    for t, y in zip(times, values):
        grid.observe(t, y)
    assert grid.n_observations == len(times) and grid.history[0].shape == (len(times),)


# ------------------------------------------------------------ evaluation in time
def test_true_timing_scores_as_the_known_phase_evaluation(library):
    times, values, duration = replay(library, "lift", 1.3, rate=40.0)
    predictor = make_timed_predictor("library", library)
    in_time = evaluate_in_time(predictor, times, values, (0.25, 0.5, 0.75), "true")
    known = evaluate_trajectory(make_predictor("library", library), values, (0.25, 0.5, 0.75),
                                phase=times / times[-1])
    np.testing.assert_allclose(in_time["mean_distance"], known["mean_distance"], rtol=1e-9)
    assert in_time["duration"] == [pytest.approx(times[-1])] * 3
    assert predictor.timing["duration"] == 0.0                     # restored


def test_live_timing_of_a_slow_replay_scores_close_to_true(library):
    """The wave at 0.7x: by half the movement the duration within 3 %, the error within 5 % of the range."""
    times, values, _ = replay(library, "wave", 0.7, rate=50.0)
    predictor = make_timed_predictor("library", library)
    live = evaluate_in_time(predictor, times, values, (0.5, 0.75), "live")
    true = evaluate_in_time(predictor, times, values, (0.5, 0.75), "true")
    assert max(live["mean_distance"]) < 0.05 * library.data_scale().max()
    assert max(true["mean_distance"]) < max(live["mean_distance"])
    assert live["duration"][0] == pytest.approx(times[-1], rel=0.03)
    assert 0 <= min(live["coverage"]["2"]) and max(live["coverage"]["2"]) <= 1


def test_gaussian_crps_matches_its_integral_definition():
    mean, variance, truth = 0.3, 0.5 ** 2, 1.1
    x = np.linspace(-10, 10, 200_001)
    cdf = 0.5 * (1 + np.vectorize(math.erf)((x - mean) / math.sqrt(2 * variance)))
    integral = np.trapezoid((cdf - (x >= truth)) ** 2, x)
    assert gaussian_crps(np.array(mean), np.array(variance), np.array(truth)) == pytest.approx(integral, rel=1e-4)


def test_score_in_time_needs_a_remainder(library):
    times, values, _ = replay(library, "reach", 1.0, rate=20.0)
    predictor = make_timed_predictor("library", library)
    for t, y in zip(times, values):
        prediction = predictor.observe(t, y)
    with pytest.raises(ValueError, match="nothing left to predict"):
        score_in_time([prediction], times, values)
