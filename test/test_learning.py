"""Online library growth (issue 14): incremental primitives, the end-of-movement decision, its replay."""

import numpy as np
import pytest

from promp_predictor_ros.core import ProMPLibrary
from promp_predictor_ros.core.promp import DEFAULT_COVARIANCE_REGULARIZATION, scatter_from_covariance

PHASE = np.linspace(0.0, 1.0, 120)


def reach_demos(n, rng, dofs=2):
    """Noisy, scaled and time-varied demos of one 2-D movement with their time stamps."""
    demos, stamps = [], []
    for _ in range(n):
        size = rng.uniform(0.8, 1.2)
        demo = np.c_[size * np.sin(np.pi * PHASE), PHASE ** 2 + rng.normal(0, 0.05)][:, :dofs]
        demos.append(demo + rng.normal(0, 0.01, demo.shape))
        stamps.append(np.linspace(0.0, rng.uniform(1.8, 2.4), len(PHASE)))
    return demos, stamps


def wave_demos(n, rng):
    return [np.c_[np.cos(4 * PHASE) * rng.uniform(0.9, 1.1), -PHASE + rng.normal(0, 0.05)] for _ in range(n)]


def assert_primitive_close(p, q):
    np.testing.assert_allclose(p.mean, q.mean, rtol=1e-10, atol=1e-12 * np.abs(q.mean).max())
    np.testing.assert_allclose(p.covariance, q.covariance, rtol=1e-8, atol=1e-11 * np.abs(q.covariance).max())
    np.testing.assert_allclose(p.weight_scatter, q.weight_scatter, rtol=1e-8,
                               atol=1e-11 * np.abs(q.weight_scatter).max())
    assert p.n_demos == q.n_demos and p.timed_demos == q.timed_demos
    assert p.duration == pytest.approx(q.duration, rel=1e-12)
    assert p.duration_std == pytest.approx(q.duration_std, rel=1e-9, abs=1e-12)


# ----------------------------------------------------------------- incremental statistics
def test_demonstrations_added_one_by_one_give_the_batch_trained_primitive():
    rng = np.random.default_rng(1)
    demos, stamps = reach_demos(6, rng)
    waves = wave_demos(3, rng)
    library = ProMPLibrary.train({"wave": waves, "reach": demos[:1]}, n_basis=12,
                                 timestamps={"wave": None, "reach": stamps[:1]}, dof_names=["x", "y"])
    for k in range(1, 6):
        library = library.add_demonstration("reach", demos[k], stamps[k])
        batch = ProMPLibrary.train({"reach": demos[:k + 1]}, n_basis=12, timestamps={"reach": stamps[:k + 1]},
                                   dof_names=["x", "y"])
        assert_primitive_close(library["reach"], batch["reach"])
    assert library.names == ("wave", "reach") and library["wave"] is not None


def test_a_new_primitive_starts_from_one_demonstration_and_its_prior_is_replaced_by_the_second():
    rng = np.random.default_rng(2)
    demos, stamps = reach_demos(3, rng)
    library = ProMPLibrary.train({"wave": wave_demos(4, rng)}, n_basis=10, dof_names=["x", "y"])
    grown = library.add_demonstration("reach", demos[0], stamps[0])
    assert library.names == ("wave",) and grown.names == ("wave", "reach")       # the old one is unchanged
    first = grown["reach"]
    assert first.n_demos == 1 and first.duration == pytest.approx(stamps[0][-1]) and first.duration_std == 0
    np.testing.assert_array_equal(first.weight_scatter, 0.0)
    np.testing.assert_allclose(first.covariance, library.one_demo_covariance(first.mean))
    np.linalg.cholesky(first.covariance)
    batch_one = ProMPLibrary.train({"reach": demos[:1]}, n_basis=10, timestamps={"reach": stamps[:1]})["reach"]
    np.testing.assert_allclose(first.mean, batch_one.mean, rtol=1e-12)
    # the prior is the pooled covariance, scaled: wider than the 1e-6 a one-demo batch primitive gets
    assert np.trace(first.covariance) > 100 * np.trace(batch_one.covariance)
    second = grown.add_demonstration("reach", demos[1], stamps[1])["reach"]
    batch_two = ProMPLibrary.train({"reach": demos[:2]}, n_basis=10, timestamps={"reach": stamps[:2]},
                                   dof_names=["x", "y"])["reach"]
    assert_primitive_close(second, batch_two)


def test_the_prior_scales_with_the_new_demonstrations_range_per_dof():
    rng = np.random.default_rng(3)
    library = ProMPLibrary.train({"wave": wave_demos(4, rng)}, n_basis=8, dof_names=["x", "y"])
    small = library.add_demonstration("a", np.c_[0.1 * PHASE, PHASE])["a"].block_covariances()
    large = library.add_demonstration("b", np.c_[1.0 * PHASE, PHASE])["b"].block_covariances()
    # x: ten times the range, a hundred times the variance (less the regularization, shared by the DoFs)
    assert 80 < np.trace(large[0]) / np.trace(small[0]) <= 100
    assert np.trace(large[1]) == pytest.approx(np.trace(small[1]), rel=0.05)


def test_untimed_demonstrations_do_not_count_in_the_duration():
    rng = np.random.default_rng(4)
    demos, stamps = reach_demos(3, rng)
    library = ProMPLibrary.train({"reach": demos[:2]}, n_basis=8, timestamps={"reach": stamps[:2]})
    untimed = library.add_demonstration("reach", demos[2])["reach"]
    batch = ProMPLibrary.train({"reach": demos[:2]}, n_basis=8, timestamps={"reach": stamps[:2]})["reach"]
    assert untimed.n_demos == 3 and untimed.timed_demos == 2
    assert untimed.duration == pytest.approx(batch.duration)
    assert untimed.duration_std == pytest.approx(batch.duration_std)


def test_reconstructed_statistics_undo_the_regularization():
    rng = np.random.default_rng(5)
    demos, _ = reach_demos(5, rng)
    primitive = ProMPLibrary.train({"reach": demos}, n_basis=9)["reach"]
    rebuilt = scatter_from_covariance(primitive.covariance, primitive.n_demos, DEFAULT_COVARIANCE_REGULARIZATION)
    np.testing.assert_allclose(rebuilt, primitive.weight_scatter, rtol=1e-7,
                               atol=1e-10 * np.abs(primitive.weight_scatter).max())
    # a covariance not made by training (here a diagonal one) still gives a positive semi-definite scatter
    made = scatter_from_covariance(np.diag([1.0, 1e-6, 2.0]), 4)
    assert np.linalg.eigvalsh(made).min() >= -1e-12


@pytest.mark.parametrize("bad, message", [
    (np.zeros((10, 3)), "3 DoFs, expected 2"),
    (np.full((10, 2), np.nan), "NaN or Inf"),
    (np.zeros((1, 2)), "T >= 2"),
])
def test_a_bad_demonstration_is_refused_and_the_library_unchanged(bad, message):
    library = ProMPLibrary.train({"wave": wave_demos(3, np.random.default_rng(6))}, n_basis=8)
    with pytest.raises(ValueError, match=message):
        library.add_demonstration("wave", bad)
    assert library["wave"].n_demos == 3
    with pytest.raises(ValueError, match="printable"):
        library.add_demonstration("bad\nname", np.zeros((10, 2)))
