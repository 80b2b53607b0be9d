"""The core's equations against independent computations."""

from pathlib import Path

import numpy as np
import pytest

from promp_predictor_ros.cli_support import load_params_file
from promp_predictor_ros.core import ProMPLibrary, RBFBasis, blend, condition, fit_weights, make_predictor, train_promp
from promp_predictor_ros.core.library_method.conditioning import MIN_NOISE_RATIO
from promp_predictor_ros.core.metrics import mahalanobis_error, mean_distance, novelty

#: The library method's tests run with both kernels (numpy and compiled).
pytestmark = pytest.mark.usefixtures("each_kernel")

PHASE = np.linspace(0.0, 1.0, 100)
#: The parameters re-tuned for an Eq. 8 fit that follows the movement (issue 13).
ADAPTIVE = load_params_file(Path(__file__).resolve().parent.parent / "config" / "adaptive.yaml")
HEAVY_TAILED = load_params_file(Path(__file__).resolve().parent.parent / "config" / "heavy_tailed_prior.yaml")
CONVEX = load_params_file(Path(__file__).resolve().parent.parent / "config" / "convex_prior.yaml")


def bump(center, width, height):
    return height * np.exp(-0.5 * ((PHASE - center) / width) ** 2)


def two_primitive_library(n_basis=20, n_dofs=1, seed=0):
    rng = np.random.default_rng(seed)
    demos = {
        "bump": [np.stack([bump(0.5 + rng.normal(0, 0.02), 0.15, 1 + rng.normal(0, 0.05)) * (1 + d)
                           for d in range(n_dofs)], axis=1) for _ in range(12)],
        "ramp": [np.stack([PHASE * (1 + rng.normal(0, 0.05)) + 0.3 * np.sin(3 * PHASE) - d
                           for d in range(n_dofs)], axis=1) for _ in range(12)],
    }
    return ProMPLibrary.train(demos, n_basis=n_basis)


def test_basis_is_normalized_with_centers_spanning_the_phase():
    basis = RBFBasis(12)
    psi = basis(np.linspace(-0.2, 1.2, 57))
    np.testing.assert_allclose(psi.sum(axis=1), 1.0)
    assert psi.shape == (57, 12) and np.all(psi > 0)
    np.testing.assert_allclose(basis.centers, np.arange(12) / 11)
    # Each function peaks at its own center (Gaussian of variance 1/M^2 before normalization).
    assert np.all(np.argmax(basis(basis.centers), axis=1) == np.arange(12))
    raw = np.exp(-0.5 * (0.3 - basis.centers) ** 2 * 144)
    np.testing.assert_allclose(basis(0.3)[0], raw / raw.sum())


def test_eq1_ridge_regression_matches_lstsq_of_augmented_system():
    basis = RBFBasis(10)
    z = np.linspace(0, 1, 40)
    x = np.stack([np.sin(3 * z), z ** 2], axis=1)
    ridge = 0.3
    psi = basis(z)
    augmented = np.vstack([psi, np.sqrt(ridge) * np.eye(10)])
    expected = np.linalg.lstsq(augmented, np.vstack([x, np.zeros((10, 2))]), rcond=None)[0].T
    np.testing.assert_allclose(fit_weights(basis, z, x, ridge), expected, atol=1e-10)


def test_promp_mean_and_covariance_are_the_sample_statistics_of_demo_weights():
    basis = RBFBasis(8)
    rng = np.random.default_rng(1)
    demos = [np.stack([np.sin(3 * PHASE + rng.normal(0, .2)), np.cos(PHASE) + rng.normal(0, .1)], 1)
             for _ in range(6)]
    promp = train_promp("p", demos, basis, covariance_regularization=0.0)
    weights = np.array([fit_weights(basis, PHASE, d).reshape(-1) for d in demos])
    np.testing.assert_allclose(promp.mean.reshape(-1), weights.mean(axis=0))
    np.testing.assert_allclose(promp.covariance, np.cov(weights.T), atol=1e-12)
    # Demos of different lengths are normalized to phase: same shape, different sampling.
    short = [np.sin(3 * np.linspace(0, 1, 30)), np.sin(3 * np.linspace(0, 1, 300))]
    assert np.allclose(*[fit_weights(basis, np.linspace(0, 1, len(s)), s[:, None]) for s in short], atol=0.05)


def test_promp_duration_comes_from_time_stamps_else_one_second():
    basis = RBFBasis(8)
    demos = [np.sin(PHASE), np.sin(PHASE)]
    stamps = [np.linspace(10, 12, 100), np.linspace(0, 3, 100)]
    assert train_promp("p", demos, basis, timestamps=stamps).duration == pytest.approx(2.5)
    assert train_promp("p", demos, basis).duration == 1.0
    single = train_promp("p", demos[:1], basis)
    np.linalg.cholesky(single.covariance)  # positive definite with one demo


def test_eq5_rls_without_forgetting_equals_batch_ridge_regression():
    library = two_primitive_library(n_basis=15, n_dofs=2)
    predictor = make_predictor("library", library, forgetting_factor=1.0)
    z = np.sort(np.random.default_rng(2).uniform(0, 1, 60))
    x = np.stack([np.sin(4 * z), z ** 3], axis=1)
    for phase, y in zip(z, x):
        predictor.update(phase, y)
    # P_0 = I and w_0 = 0 make RLS the ridge regression with gamma = 1.
    np.testing.assert_allclose(predictor.target_weights, fit_weights(library.basis, z, x, ridge=1.0), atol=1e-9)


def test_eq5_forgetting_weights_old_samples_less():
    library = two_primitive_library(n_basis=15)
    z = np.linspace(0, 0.5, 51)
    x = np.where(z < 0.25, 0.0, 1.0)
    forgetting = 0.8
    predictor = make_predictor("library", library, forgetting_factor=forgetting)
    for phase, y in zip(z, x):
        predictor.update(phase, [y])
    # Exponentially weighted ridge: sample i weighs lambda^((z_k - z_i)/0.01); the prior weighs lambda^(z_k/0.01).
    weights = forgetting ** ((z[-1] - z) / 0.01)
    psi = library.basis(z)
    gram = psi.T @ (weights[:, None] * psi) + forgetting ** ((z[-1] - z[0]) / 0.01) * np.eye(15)
    expected = np.linalg.solve(gram, psi.T @ (weights * x))
    np.testing.assert_allclose(predictor.target_weights[0], expected, rtol=1e-6, atol=1e-8)


def test_eq2_conditioning_equals_the_closed_form_gaussian_posterior():
    rng = np.random.default_rng(3)
    n_dofs, n_basis, n_rows = 3, 9, 5
    root = rng.normal(size=(n_dofs, n_basis, n_basis))
    covariance = root @ np.swapaxes(root, 1, 2) + 0.1 * np.eye(n_basis)
    mean = rng.normal(size=(n_dofs, n_basis))
    rows = RBFBasis(n_basis)(rng.uniform(0, 1, n_rows))
    values = rng.normal(size=(n_dofs, n_rows))
    noise = rng.uniform(0.01, 0.5, size=(n_dofs, n_rows))
    post_mean, post_cov = condition(mean, covariance, rows, values, noise)
    for d in range(n_dofs):
        # Information form: Sigma'^-1 = Sigma^-1 + H^T R^-1 H; mu' = Sigma' (Sigma^-1 mu + H^T R^-1 y).
        precision = np.linalg.inv(covariance[d]) + rows.T @ np.diag(1 / noise[d]) @ rows
        expected_cov = np.linalg.inv(precision)
        expected_mean = expected_cov @ (np.linalg.solve(covariance[d], mean[d]) + rows.T @ (values[d] / noise[d]))
        np.testing.assert_allclose(post_cov[d], expected_cov, atol=1e-9)
        np.testing.assert_allclose(post_mean[d], expected_mean, atol=1e-8)


def test_eq2_zero_rows_are_no_observation():
    rng = np.random.default_rng(4)
    root = rng.normal(size=(1, 6, 6))
    covariance = root @ np.swapaxes(root, 1, 2) + np.eye(6)
    mean = rng.normal(size=(1, 6))
    rows = RBFBasis(6)([0.2, 0.7])
    padded = np.vstack([rows, np.zeros((3, 6))])
    a = condition(mean, covariance, rows, np.array([[1.0, 2.0]]), np.array([[0.1, 0.2]]))
    b = condition(mean, covariance, padded, np.array([[1.0, 2.0, 5, 6, 7]]), np.array([[0.1, 0.2, 1, 1, 1]]))
    np.testing.assert_allclose(a[0], b[0])
    np.testing.assert_allclose(a[1], b[1])


def test_eq2_noise_far_below_the_prior_is_raised_to_the_bound_on_the_jitter():
    """A via-point's variance counts as at least MIN_NOISE_RATIO times the prior's at it: the same posterior
    as with the noise raised to that, finite and positive semi-definite where the prior is 1e22 times the noise."""
    rng = np.random.default_rng(5)
    n_dofs, n_basis, n_rows = 2, 8, 12                          # more via-points than weights: S is singular
    root = rng.normal(size=(n_dofs, n_basis, n_basis))
    covariance = 1e12 * (root @ np.swapaxes(root, 1, 2) + 0.1 * np.eye(n_basis))
    mean = rng.normal(size=(n_dofs, n_basis)) * 1e6
    rows = RBFBasis(n_basis)(rng.uniform(0, 1, n_rows))
    values = rng.normal(size=(n_dofs, n_rows))
    noise = np.full((n_dofs, n_rows), 1e-8)
    prior_variance = np.einsum("km,dml,kl->dk", rows, covariance, rows)
    raised = MIN_NOISE_RATIO * prior_variance
    assert (raised > 1e3 * noise).all()
    post_mean, post_cov = condition(mean, covariance, rows, values, noise)
    expected_mean, expected_cov = condition(mean, covariance, rows, values, raised * (1 + 1e-12))
    np.testing.assert_allclose(post_mean, expected_mean, rtol=0, atol=1e-9 * np.abs(mean).max())
    np.testing.assert_allclose(post_cov, expected_cov, rtol=0, atol=1e-9 * np.abs(covariance).max())
    assert np.isfinite(post_mean).all() and np.isfinite(post_cov).all()
    assert (np.linalg.eigvalsh(post_cov).min(axis=1) >= -1e-9 * np.abs(post_cov).max(axis=(1, 2))).all()
    # The observed values are met to within the raised noise's standard deviation (and the prior's 1e6 is gone).
    assert np.abs(np.einsum("km,dm->dk", rows, post_mean) - values).max() < 10 * np.sqrt(raised.max())


def test_eq13_14_blend_of_one_primitive_unscaled_is_that_primitive():
    library = two_primitive_library(n_dofs=2)
    means = library.stacked_means()
    blocks = np.stack([p.block_covariances() for p in library.primitives])
    mean, cov = blend(np.array([1.0, 0.0]), np.ones((2, 2)), np.zeros((2, 2)), means, blocks)
    np.testing.assert_array_equal(mean, means[0])
    np.testing.assert_array_equal(cov, blocks[0])


def test_eq13_14_blend_is_the_law_of_the_weighted_sum():
    library = two_primitive_library(n_dofs=1)
    means = library.stacked_means()
    blocks = np.stack([p.block_covariances() for p in library.primitives])
    d, u, v = np.array([0.3, 0.7]), np.array([[2.0], [-0.5]]), np.array([[1.0], [3.0]])
    mean, cov = blend(d, u, v, means, blocks)
    np.testing.assert_allclose(mean[0], 0.3 * (2 * means[0, 0] + 1) + 0.7 * (-0.5 * means[1, 0] + 3))
    np.testing.assert_allclose(cov[0], (0.3 * 2) ** 2 * blocks[0, 0] + (0.7 * 0.5) ** 2 * blocks[1, 0])


def test_scale_and_shift_fit_recovers_an_affine_copy_of_the_only_primitive():
    rng = np.random.default_rng(5)
    library = ProMPLibrary.train({"bump": [bump(0.4 + rng.normal(0, .01), 0.2, 1) for _ in range(8)]}, n_basis=20)
    truth = 1.8 * library.primitives[0].trajectory(library.basis, PHASE)[0][:, 0] - 0.7
    # Strong data rows and a weak scale penalty (the defaults deliberately hold u near 1).
    predictor = make_predictor("library", library, scale_penalty=0.01, continuity_weight=10.0)
    for k in range(70):
        prediction = predictor.update(PHASE[k], [truth[k]])
    assert prediction.contributions == pytest.approx([1.0])
    assert prediction.scale[0, 0] == pytest.approx(1.8, abs=0.1)
    assert prediction.shift[0, 0] == pytest.approx(-0.7, abs=0.1)
    assert mean_distance(prediction, PHASE, truth) < 0.05


@pytest.mark.parametrize("fit_forgetting_factor", [0.7, 0.99])
@pytest.mark.parametrize("dof, linear_beyond", [(1.0, 1e6), (1e6, 1e6), (1e6, 1.0)])
def test_eq8_solution_minimizes_the_data_rows_plus_the_student_t_prior(fit_forgetting_factor, dof, linear_beyond):
    """(u, v) minimizes theta^T R theta - 2 q^T theta + K (nu + 1) [log(1 + eta(x_u) / nu) + log(1 + eta(x_v) / nu)],
    x_u = log u / sigma_u, x_v = v / (sigma_v range), K = weight range^2, R and q the (forgotten) data rows only
    (the prior is not forgotten), sigma_u widened by the spread of the demonstrations' scale, eta(x) = 2 c^2
    (sqrt(1 + x^2 / c^2) - 1) the pseudo-Huber distance (x^2 at c = 1e6; c = 1: quadratic within one sd);
    nu = c = 1e6 is the Gaussian prior. Found here by a generic minimizer from the prior's center and from the
    data's solution instead of reweighted least squares."""
    from scipy.optimize import minimize

    library = two_primitive_library(n_dofs=2)
    truth = 1.6 * library.primitives[0].trajectory(library.basis, PHASE)[0] + 0.3
    # continuity_weight 0.5: with the defaults' 0.89 the second primitive's v is 1.94 (far out in the prior) and at
    # fit_forgetting_factor 0.7 the 4 reweighted solves leave it 3 % of a range from the minimum with the heavy and
    # the linear tail (FIT_PRIOR_ITERATIONS)
    params = dict(fit_forgetting_factor=fit_forgetting_factor, fit_prior_weight=0.3, fit_scale_prior_std=0.4,
                  fit_shift_prior_std=0.2, fit_prior_dof=dof, fit_prior_linear_beyond=linear_beyond,
                  scale_penalty=1.0, continuity_weight=0.5)
    predictor = make_predictor("library", library, **params)

    def huber(squared):
        return squared if linear_beyond >= 1e6 else 2 * linear_beyond ** 2 * (
            np.sqrt(1 + squared / linear_beyond ** 2) - 1)

    for k in range(40):
        prediction = predictor.update(PHASE[k], truth[k])
    information, vector = predictor.state.fit_information, predictor.state.fit_vector
    data_range = library.data_scale()
    for n in range(2):
        for d in range(2):
            # sigma_u^2 = 0.4^2 + the variance of the demonstrations' least-squares scale onto the mean
            mean = library.primitives[n].mean[d]
            block = library.primitives[n].covariance[d * 20:(d + 1) * 20, d * 20:(d + 1) * 20]
            design = np.column_stack([mean, np.ones(20)])
            scale_row = np.linalg.pinv(design)[0]                  # u of lstsq(design, w) is scale_row @ w
            cost = 0.3 * data_range[d] ** 2
            scale_variance = 0.4 ** 2 + scale_row @ block @ scale_row
            shift_variance = (0.2 * data_range[d]) ** 2

            def objective(theta, n=n, d=d, cost=cost, scale_variance=scale_variance, shift_variance=shift_variance):
                u, v = np.exp(theta[0]), theta[1]
                point = np.array([u, v])
                return (point @ information[n, d] @ point - 2 * vector[n, d] @ point
                        + cost * (dof + 1) * (np.log1p(huber(theta[0] ** 2 / scale_variance) / dof)
                                              + np.log1p(huber(v ** 2 / shift_variance) / dof)))

            data_solution = np.linalg.solve(information[n, d], vector[n, d])
            starts = [[0.0, 0.0], [np.log(max(data_solution[0], 0.05)), data_solution[1]]]
            best = min((minimize(objective, start, method="Nelder-Mead",
                                 options=dict(xatol=1e-10, fatol=1e-14, maxiter=20000)) for start in starts),
                       key=lambda result: result.fun)
            # The reweighted solves converge linearly, slower with the linear and the heavy tail
            # (FIT_PRIOR_ITERATIONS)
            tolerance = 1e-5 if dof > 1e3 and linear_beyond >= 1e6 else 1e-2
            assert prediction.scale[n, d] == pytest.approx(np.exp(best.x[0]), rel=tolerance)
            assert prediction.shift[n, d] == pytest.approx(best.x[1], abs=tolerance * data_range[d])


def test_eq8_prior_loses_its_weight_as_the_movement_is_seen():
    """The prior is not forgotten but the data accumulate: a scaled and shifted copy of a primitive pulls
    (u, v) from the prior (1, 0) at the first sample to the truth later, with config/adaptive.yaml."""
    rng = np.random.default_rng(5)
    library = ProMPLibrary.train({"bump": [bump(0.4 + rng.normal(0, .01), 0.2, 1) for _ in range(8)]}, n_basis=20)
    truth = 1.8 * library.primitives[0].trajectory(library.basis, PHASE)[0][:, 0] - 0.7
    predictor = make_predictor("library", library, **ADAPTIVE)
    errors = []
    for k in range(70):
        prediction = predictor.update(PHASE[k], [truth[k]])
        errors.append(abs(prediction.scale[0, 0] - 1.8))
    assert errors[0] > 0.5 and errors[-1] < 0.1


def test_baseline_conditions_the_most_likely_primitive_on_all_observations():
    library = two_primitive_library(n_basis=10, n_dofs=2)
    truth = library.primitives[1].trajectory(library.basis, PHASE)[0] + 0.01
    predictor = make_predictor("baseline", library, observation_noise=0.05)
    for k in range(30):
        prediction = predictor.update(PHASE[k], truth[k])
    assert prediction.chosen == 1 and prediction.contributions.tolist() == [0.0, 1.0]
    # Gain form of Eq. 2 over the full D*M covariance with every observation stacked as a via-point.
    promp = library.primitives[1]
    psi = library.basis(PHASE[:30])
    rows = np.kron(np.eye(2), psi)                                   # DoF-major stacking
    noise = np.repeat((0.05 * library.data_scale()) ** 2, 30)
    innovation = rows @ promp.covariance @ rows.T + np.diag(noise)
    gain = promp.covariance @ rows.T @ np.linalg.inv(innovation)
    expected_mean = promp.mean.reshape(-1) + gain @ (truth[:30].T.reshape(-1) - rows @ promp.mean.reshape(-1))
    expected_cov = promp.covariance - gain @ rows @ promp.covariance
    np.testing.assert_allclose(prediction.weight_mean.reshape(-1), expected_mean, atol=1e-6)
    for d in range(2):
        block = slice(10 * d, 10 * d + 10)
        np.testing.assert_allclose(prediction.weight_covariance[d], expected_cov[block, block], atol=1e-8)


def half_observed_errors(library, truth, **params):
    errors = {}
    for method in ("library", "baseline"):
        predictor = make_predictor(method, library, **params)
        for k in range(50):
            prediction = predictor.update(PHASE[k], [truth[k]])
        errors[method] = mean_distance(prediction, PHASE, truth)
    return errors


def test_library_method_beats_baseline_on_shifted_primitive_and_matches_in_library():
    library = two_primitive_library()
    in_library = library.primitives[0].trajectory(library.basis, PHASE)[0][:, 0]
    errors = {name: half_observed_errors(library, truth)
              for name, truth in {"in_library": in_library, "shifted": in_library + 1.5}.items()}
    assert errors["shifted"]["library"] < 0.5 * errors["shifted"]["baseline"]
    assert errors["in_library"]["library"] < 1.5 * errors["in_library"]["baseline"] + 0.02
    assert errors["in_library"]["baseline"] < 0.1


@pytest.mark.parametrize(("params", "scale", "shift"),
                         [(HEAVY_TAILED, 1.0, 1.5), (HEAVY_TAILED, 1.6, 0.0), (CONVEX, 1.0, 1.5)],
                         ids=["heavy_tailed-shifted", "heavy_tailed-scaled", "convex-shifted"])
def test_with_the_heavy_tailed_prior_eq8_follows_a_copy_far_outside_the_librarys_spread(params, scale, shift):
    """The bump shifted by 1.5 ranges or scaled by 1.6, far outside the width of the Student-t prior of
    config/heavy_tailed_prior.yaml (0.05 of a range, 0.05 in log u), or shifted, far outside the pseudo-Huber
    prior of config/convex_prior.yaml (0.06 of a range, linear beyond 0.8 sd): by 50 % observed the data have
    overruled it, u and v within 10 % of the truth, and the bump (not the ramp) explains the movement (with
    config/adaptive.yaml the shifted bump goes to the ramp: Eq. 10's shift prior favours the ramp's smaller v).
    The convex prior's u of the scaled bump stays short (1.35 at 50 %, 1.40 at 75 %: its linear tail still
    pulls where the Student-t's has let go)."""
    library = two_primitive_library()
    truth = scale * library.primitives[0].trajectory(library.basis, PHASE)[0][:, 0] + shift
    predictor = make_predictor("library", library, **params)
    for k in range(50):
        prediction = predictor.update(PHASE[k], [truth[k]])
    assert prediction.scale[0, 0] == pytest.approx(scale, rel=0.1)
    assert prediction.shift[0, 0] == pytest.approx(shift, abs=0.1 * max(shift, library.data_scale()[0]))
    assert prediction.contributions[0] > 0.9


def test_metrics_against_direct_computation():
    library = two_primitive_library()
    predictor = make_predictor("library", library)
    truth = np.sin(3 * PHASE)
    for k in range(40):
        prediction = predictor.update(PHASE[k], [truth[k]])
    mean, variance = prediction.evaluate(PHASE[40:])
    assert mean_distance(prediction, PHASE, truth) == pytest.approx(np.mean(np.abs(mean[:, 0] - truth[40:])))
    assert mahalanobis_error(prediction, PHASE, truth) == pytest.approx(
        np.mean(np.abs(mean[:, 0] - truth[40:]) / np.sqrt(variance[:, 0])))
    promp = library.primitives[0]
    result = novelty(promp, library.basis, PHASE, truth, observation_variance=[0.01])
    prim_mean, prim_var = promp.trajectory(library.basis, PHASE)
    distance = np.abs(truth - prim_mean[:, 0])
    assert result["n_d"] == pytest.approx((distance.mean(), distance.std()))
    maha = distance / np.sqrt(prim_var[:, 0] + 0.01)
    assert result["n_m"] == pytest.approx((maha.mean(), maha.std()))
    assert novelty(promp, library.basis, PHASE, prim_mean, [0.01])["n_d"] == (0.0, 0.0)


def test_prediction_grid_and_shapes():
    library = two_primitive_library(n_dofs=3)
    for method in ("library", "baseline"):
        prediction = make_predictor(method, library, horizon=37).update(0.1, [0.0, 0.5, -1.0])
        assert prediction.phase.shape == (37,) and prediction.phase[0] == 0 and prediction.phase[-1] == 1
        assert prediction.mean.shape == prediction.variance.shape == (37, 3)
        assert prediction.contributions.shape == (2,) and prediction.scale.shape == (2, 3)
        assert prediction.contributions.sum() == pytest.approx(1.0)
        mean, variance = prediction.evaluate(prediction.phase)
        np.testing.assert_allclose(mean, prediction.mean)
        np.testing.assert_allclose(variance, prediction.variance)


def test_the_range_floor_holds_the_scale_of_a_dof_that_hardly_moves_next_to_the_others():
    """config/convex_prior.yaml on a bump whose second DoF spans 2 % of the first's (as the arm's joint3): the
    movement is the bump with that DoF 3x. Without the floor u follows it (2.9); with
    fit_scale_prior_range_floor 0.2 (its sigma_u narrowed 10x) u stays at 1 and the shift takes the rest."""
    rng = np.random.default_rng(3)
    demos = {"bump": [np.stack([bump(0.5 + rng.normal(0, 0.02), 0.15, 1 + rng.normal(0, 0.05)),
                                0.02 * bump(0.5 + rng.normal(0, 0.02), 0.15, 1 + rng.normal(0, 0.05))], axis=1)
                      for _ in range(12)],
             "ramp": [np.stack([PHASE, 0.02 * PHASE], axis=1) * (1 + rng.normal(0, 0.05)) for _ in range(12)]}
    library = ProMPLibrary.train(demos, n_basis=20)
    truth = library.primitives[0].trajectory(library.basis, PHASE)[0] * np.array([1.0, 3.0])
    scales = {}
    for floor in (0.0, 0.2):
        predictor = make_predictor("library", library, **{**CONVEX, "fit_scale_prior_range_floor": floor})
        for k in range(50):
            prediction = predictor.update(PHASE[k], truth[k])
        assert prediction.contributions[0] > 0.99
        scales[floor] = prediction.scale[0]
    assert scales[0.0][1] == pytest.approx(3.0, rel=0.1) and scales[0.2][1] == pytest.approx(1.0, abs=0.02)
    np.testing.assert_allclose([scales[0.0][0], scales[0.2][0]], 1.0, atol=0.02)     # the large DoF untouched


@pytest.mark.parametrize("params", [{}, CONVEX], ids=["defaults", "convex_prior"])
def test_eq10_a_dof_that_hardly_moves_does_not_decide_alone_which_primitive_explains_the_movement(params):
    """Two primitives, bumps at different times on DoF 0 and a second DoF that spans 2 % of the first's (as the
    arm's joint3): the movement is primitive a on DoF 0 and 3x primitive b on DoF 1. Counted in its own range
    (fit_scale_prior_range_floor 0), DoF 1 is three ranges off a and b is chosen at 75 % observed; counted in
    units of 0.2 x the largest range (Eq. 10's effective range), a is kept throughout."""
    rng = np.random.default_rng(3)

    def demonstration(center, small_center):
        return np.stack([bump(center + rng.normal(0, 0.02), 0.15, 1 + rng.normal(0, 0.05)),
                         0.02 * bump(small_center + rng.normal(0, 0.02), 0.1, 1 + rng.normal(0, 0.05))], axis=1)

    library = ProMPLibrary.train({"a": [demonstration(0.6, 0.3) for _ in range(12)],
                                  "b": [demonstration(0.35, 0.7) for _ in range(12)]}, n_basis=20)
    truth = np.stack([library.primitives[0].trajectory(library.basis, PHASE)[0][:, 0],
                      3 * library.primitives[1].trajectory(library.basis, PHASE)[0][:, 1]], axis=1)
    chosen = {}
    for floor in (0.0, 0.2):
        predictor = make_predictor("library", library, **{**params, "fit_scale_prior_range_floor": floor})
        chosen[floor] = []
        for k in range(100):
            prediction = predictor.update(PHASE[k], truth[k])
            if k in (75, 99):
                chosen[floor].append(prediction.contributions[0])
    assert max(chosen[0.0]) < 0.01 and min(chosen[0.2]) > 0.99
