"""Eq. 8: every primitive fitted to the observed trajectory by a scale u_n and a shift v_n per DoF.

The fit is a recursive least squares in information form, R theta = q with
theta = (u, v), over the data rows b_m (u mu_m + v - w-hat_m) at the centers,
h1 (u E[X_n(t_k)] + v - o) for continuity with the last observation o, and
h2 (u - scale_penalty_target), the soft constraint on u as printed. Each sample
adds its rows weighted by the phase it covers, after forgetting the old ones
per ``phase_unit`` of phase. h2 is multiplied by the DoF's range, so that a
unit of scale costs as much as a range of value.

The prior on (u, v) is a pair of pseudo-observations that are not forgotten:
they are added to R and q when (u, v) is solved and never enter the state,
so their weight relative to the data falls as the movement is seen. They are
Student-t with ``fit_prior_dof`` degrees of freedom nu (the Gaussian prior at
the upper end) of the pseudo-Huber distance eta(x) = 2 c^2 (sqrt(1 + x^2 / c^2) - 1),
c = ``fit_prior_linear_beyond`` (x^2 within c standard deviations, linear beyond;
x^2 itself at the upper end): x_u = log u / sigma_u (0.5x and 2x equally
plausible) and x_v = v / (sigma_v range), each costing K (nu + 1) log(1 + eta(x) / nu)
against the data's squared residuals, K = ``fit_prior_weight`` range^2 (one standard
deviation costs as much as that many units of phase of data rows a range
off). The information ``model.fit_prior`` (N, D, 2) is P_u = K / sigma_u^2 on
log u and P_v = K / (sigma_v range)^2 on v (:mod:`.model`); on a DoF whose range
is below ``fit_scale_prior_range_floor`` F times the largest DoF's, P_u is
multiplied by (F largest / range)^2 (sigma_u narrowed by range / (F largest)),
so that a joint that hardly moves next to the others keeps u near 1 (Eq. 10 counts
such a DoF in units of the same effective range max(range, F largest), :mod:`.contributions`). A heavy tail
holds (u, v) near (1, 0) while the movement stays within the library's own
spread and lets the data take over when they say it is far out.

The minimum is found by iteratively reweighted least squares: at the last
solution (u-bar, v-bar) the prior's terms are weighted by
w(x) = (nu + 1) / (nu + eta(x)) / sqrt(1 + x^2 / c^2) (the Student-t weight
(nu + 1) / (nu + x^2) at the quadratic end), and log u ~ log u-bar + (u - u-bar) / u-bar is
the row sqrt(w P_u) / u-bar (u - u-bar (1 - log u-bar)) (Gauss-Newton);
FIT_PRIOR_ITERATIONS solves, each next one at the last solution (u-bar kept
within FIT_PRIOR_SCALE_BOUNDS, the log-normal density being 0 at u <= 0).
With a heavy (Student-t) tail the objective can have two minima, one near the prior's
center and one near the data's own solution: the solves run twice, from
(1, 0) and from the data's solution R^-1 q, and the lower objective
theta^T R theta - 2 q^T theta + the prior's cost wins (by more than FIT_START_MARGIN).
With the pseudo-Huber tail and the Gaussian nu the prior's cost is convex in
(log u, v): the two runs differ only as far as the solves have not converged.

Where R + prior has become numerically singular, det <= SINGULAR_FIT a d
(forgetting has worn away every row that informs v and the prior is off or
negligible, or the rows are collinear, as for a constant primitive with a
negligible ``scale_penalty``), (u, v) is solved with a floor prior added back
at FIT_PRIOR_FLOOR of the information it is added to: theta_0 = (1, 0) with
information lambda diag(range^2, 1), lambda = FIT_PRIOR_FLOOR (1 + a / range^2 + d).
The state keeps R as it is.
"""

from __future__ import annotations

import math

import numpy as np

from ..parameters import FIT_PRIOR_QUADRATIC
from .twins import compiled_twin

#: R of the fit is singular where det R <= SINGULAR_FIT R_uu R_vv, i.e. where 1 - rho^2 <= SINGULAR_FIT for the
#: correlation rho of u and v (it is 0.003 or more on ordinary input).
SINGULAR_FIT = 1e-12
#: Weight of the prior added back to a singular R, relative to R's own (see the module's docstring).
FIT_PRIOR_FLOOR = 1e-9
#: Reweighted solves of the prior per start (two starts per sample). Each one lowers the objective (a
#: majorize-minimize step) and they converge linearly: on the test of test_core_equations.py (scale_penalty 1)
#: the 4th leaves (u, v) within 1e-5 of the minimum with the Gaussian prior (nu = 1e6) and within 1 % of a
#: range with nu = 1 or with the pseudo-Huber c = 1 (1.7 % with c = 0.5); with the defaults' scale_penalty 0.01,
#: which informs u less, within 7e-5 and 1.2 % (nu = 1).
FIT_PRIOR_ITERATIONS = 4
#: The run from the data's solution wins only where its objective is lower by more than this fraction of the
#: objective's size: two runs that reached one minimum differ by rounding, which must not choose between them.
FIT_START_MARGIN = 1e-8
#: Stands for a weight or an information of 0 where one is divided by (no prior: its terms vanish).
NO_PRIOR = 1e-300
#: The range of u-bar at which the log-normal prior is linearized.
FIT_PRIOR_SCALE_BOUNDS = (0.05, 20.0)


def fit_scale_shift(model, settings, state, psi, approach, steps, y, scale, shift):
    """Add this sample's rows to ``state.fit_information``/``fit_vector``; write u_n, v_n (N, D).

    Primitive n's rows are at its own phase: ``psi``, ``approach`` (N, M), its w-hat_n and ``steps`` (N,).
    """
    expected_now = np.einsum("ndm,nm->nd", model.means, psi)       # E[X_n(t_k)], (N, D)
    squared_approach = approach ** 2
    h1, h2 = settings.continuity_weight ** 2, (settings.scale_penalty * model.data_scale) ** 2
    # sum_m b_m^2 mu_m^2, sum_m b_m^2 mu_m and sum_m b_m^2 mu_m w-hat_m, each (N, D)
    squares, sums = np.einsum("xndm,nm->xnd", model.mean_moments, squared_approach)
    products = np.einsum("ndm,nm,ndm->nd", model.means, squared_approach, state.target_weights)
    continuity = h1 * expected_now
    # The normal equations of the rows: R_k = sum of [u-u, u-v; v-u, v-v] products, q_k likewise.
    gram = np.empty_like(state.fit_information)
    gram[..., 0, 0] = squares + continuity * expected_now + h2
    gram[..., 0, 1] = gram[..., 1, 0] = sums + continuity
    gram[..., 1, 1] = squared_approach.sum(axis=1)[:, None] + h1
    rhs = np.empty_like(state.fit_vector)
    rhs[..., 0] = products + continuity * y + h2 * settings.scale_penalty_target
    rhs[..., 1] = np.einsum("ndm,nm->nd", state.target_weights, squared_approach) + h1 * y
    # R <- mu R + (dz / phase_unit) R_k and q likewise, mu = fit_forgetting_factor^(dz / phase_unit)
    fit_forgetting = (settings.fit_forgetting_factor ** (steps / settings.phase_unit))[:, None, None]
    weight = (steps / settings.phase_unit)[:, None, None]
    state.fit_information[:] = fit_forgetting[..., None] * state.fit_information + weight[..., None] * gram
    state.fit_vector[:] = fit_forgetting * state.fit_vector + weight * rhs
    information, vector = state.fit_information, state.fit_vector
    a, b, d = information[..., 0, 0], information[..., 0, 1], information[..., 1, 1]
    data_scale, data_shift = solve_scale_shift(model, a, b, b, d, vector[..., 0], vector[..., 1])
    prior_cost = max(settings.fit_prior_weight, NO_PRIOR) * model.data_scale ** 2
    # Two runs: from the prior's center (1, 0) and from the data's own solution; the lower objective wins
    runs = [solve_with_prior(model, settings, a, b, d, vector[..., 0], vector[..., 1], prior_cost, start_scale,
                             start_shift)
            for start_scale, start_shift in ((np.ones_like(scale), np.zeros_like(shift)), (data_scale, data_shift))]
    from_data = runs[1][2] < runs[0][2] - FIT_START_MARGIN * (np.abs(runs[0][2]) + prior_cost)
    scale[:] = np.where(from_data, runs[1][0], runs[0][0])
    shift[:] = np.where(from_data, runs[1][1], runs[0][1])


def solve_with_prior(model, settings, a, b, d, scale_vector, shift_vector, prior_cost, scale_start, shift_start):
    """(u, v) from FIT_PRIOR_ITERATIONS reweighted solves of R, q and the prior from a start, and the objective.

    The objective is theta^T R theta - 2 q^T theta + K (nu + 1) [log(1 + eta(x_u) / nu) + log(1 + eta(x_v) / nu)]
    (the data's squared residuals up to a constant, plus the prior), K = ``prior_cost``.
    """
    scale_prior, shift_prior = model.fit_prior[..., 0], model.fit_prior[..., 1]
    if settings.fit_scale_prior_range_floor > 0.0:
        scale_prior = scale_prior * effective_range_ratio(model.data_scale, settings.fit_scale_prior_range_floor) ** 2
    # sigma_u^2 = K / P_u on log u, (sigma_v range)^2 = K / P_v on v: one standard deviation costs K
    scale_variance = prior_cost / np.maximum(scale_prior, NO_PRIOR)
    shift_variance = prior_cost / np.maximum(shift_prior, NO_PRIOR)
    dof, linear_beyond = settings.fit_prior_dof, settings.fit_prior_linear_beyond
    low, high = FIT_PRIOR_SCALE_BOUNDS
    linearized_at, shift_at = np.clip(scale_start, low, high), shift_start
    for _ in range(FIT_PRIOR_ITERATIONS):
        # the weights w(x) at the last solution
        log_scale = np.log(linearized_at)
        scale_weight = prior_weight(log_scale * log_scale / scale_variance, dof, linear_beyond)
        shift_weight = prior_weight(shift_at * shift_at / shift_variance, dof, linear_beyond)
        # log u ~ t linearized at u-bar: R_uu += w P_u / u-bar^2, q_u += w P_u / u-bar^2 u-bar (1 - log u-bar);
        # v ~ t: R_vv += w P_v
        prior_information = scale_weight * scale_prior / linearized_at ** 2
        scale, shift = solve_scale_shift(model, a + prior_information, b, b, d + shift_weight * shift_prior,
                                         scale_vector + prior_information * linearized_at * (1.0 - log_scale),
                                         shift_vector)
        linearized_at, shift_at = np.clip(scale, low, high), shift
    log_scale = np.log(linearized_at)
    objective = (a * scale * scale + 2.0 * b * scale * shift + d * shift * shift
                 - 2.0 * (scale_vector * scale + shift_vector * shift)
                 + prior_cost * (prior_penalty(log_scale * log_scale / scale_variance, dof, linear_beyond)
                                 + prior_penalty(shift * shift / shift_variance, dof, linear_beyond)))
    return scale, shift, objective


def effective_range_ratio(data_scale, range_floor):
    """e_d / r_d per DoF, (D,), e_d = max(r_d, range_floor x the largest r_j) the effective range: 1 on a DoF
    within range_floor of the largest range, and everywhere at range_floor 0. P_u of Eq. 8 is multiplied by its
    square (sigma_u narrowed by r_d / e_d); Eq. 10 counts each DoF in units of e_d (:mod:`.contributions`)."""
    return np.maximum(data_scale, range_floor * data_scale.max()) / data_scale


def huber_distance(squared, linear_beyond):
    """eta(x) = 2 x^2 / (sqrt(1 + x^2 / c^2) + 1) and sqrt(1 + x^2 / c^2) from x^2; x^2 and 1 where c is at its
    upper end (the quadratic cost).

    eta is the pseudo-Huber distance 2 c^2 (sqrt(1 + x^2 / c^2) - 1), written so that it keeps its precision
    for c far above x.
    """
    if linear_beyond >= FIT_PRIOR_QUADRATIC:
        return squared, 1.0
    root = np.sqrt(1.0 + squared / (linear_beyond * linear_beyond))
    return 2.0 * squared / (root + 1.0), root


def prior_weight(squared, dof, linear_beyond):
    """The weight w(x) = (nu + 1) / (nu + eta(x)) / sqrt(1 + x^2 / c^2) of the prior's term, from x^2."""
    distance, root = huber_distance(squared, linear_beyond)
    return (dof + 1.0) / ((dof + distance) * root)


def prior_penalty(squared, dof, linear_beyond):
    """The prior's cost (nu + 1) log(1 + eta(x) / nu) of one term, in units of K, from x^2."""
    return (dof + 1.0) * np.log1p(huber_distance(squared, linear_beyond)[0] / dof)


def solve_scale_shift(model, a, b, c, d, scale_vector, shift_vector):
    """(u, v) = [a b; c d]^-1 (scale_vector, shift_vector) by Cramer's rule, with the floor prior where singular."""
    determinant = a * d - b * c
    regular = determinant > SINGULAR_FIT * a * d
    if not regular.all():
        # The prior theta_0 = (1, 0) with information lambda diag(range^2, 1) where R is singular
        squared_range = model.data_scale ** 2
        floor = np.where(regular, 0.0, FIT_PRIOR_FLOOR * (1.0 + a / squared_range + d))
        a, d = a + floor * squared_range, d + floor
        scale_vector = scale_vector + floor * squared_range
        determinant = a * d - b * c
    return (d * scale_vector - b * shift_vector) / determinant, (a * shift_vector - c * scale_vector) / determinant


@compiled_twin
def fit_scale_shift_compiled(model, settings, state, psi, approach, steps, y, scale, shift):
    """Add this sample's rows to ``state.fit_information``/``fit_vector``; write u_n, v_n (N, D).

    Primitive n's rows are at its own phase: ``psi``, ``approach`` (N, M), its w-hat_n and ``steps`` (N,).
    """
    n_prims, n_dofs = scale.shape
    h1 = settings.continuity_weight ** 2
    range_floor = settings.fit_scale_prior_range_floor * model.data_scale.max()
    for d in range(n_dofs):
        h2 = (settings.scale_penalty * model.data_scale[d]) ** 2
        squared_range = model.data_scale[d] ** 2
        # P_u narrowed where the DoF's range is below fit_scale_prior_range_floor x the largest (1 at 0)
        narrowing = 1.0
        if range_floor > model.data_scale[d]:
            narrowing = (range_floor / model.data_scale[d]) ** 2
        for n in range(n_prims):
            squared_approach = approach[n] * approach[n]
            # mu = fit_forgetting_factor^(dz / phase_unit); the rows weigh dz / phase_unit
            fit_forgetting = settings.fit_forgetting_factor ** (steps[n] / settings.phase_unit)
            weight = steps[n] / settings.phase_unit
            approach_total = squared_approach.sum()
            weighted_targets = squared_approach * state.target_weights[n, d]
            target_sum = weighted_targets.sum()
            mean = model.means[n, d]
            expected_now = mean @ psi[n]                            # E[X_n(t_k)]
            # sum_m b_m^2 mu_m^2, sum_m b_m^2 mu_m and sum_m b_m^2 mu_m w-hat_m
            squares = (mean * mean) @ squared_approach
            sums = mean @ squared_approach
            products = mean @ weighted_targets
            continuity = h1 * expected_now
            information = state.fit_information[n, d]
            vector = state.fit_vector[n, d]
            # R <- mu R + (dz / phase_unit) R_k and q likewise
            off_diagonal = fit_forgetting * information[0, 1] + weight * (sums + continuity)
            information[0, 0] = fit_forgetting * information[0, 0] + weight * (
                squares + continuity * expected_now + h2)
            information[0, 1] = off_diagonal
            information[1, 0] = off_diagonal
            information[1, 1] = fit_forgetting * information[1, 1] + weight * (approach_total + h1)
            vector[0] = fit_forgetting * vector[0] + weight * (
                products + continuity * y[d] + h2 * settings.scale_penalty_target)
            vector[1] = fit_forgetting * vector[1] + weight * (target_sum + h1 * y[d])
            # Two runs: from the prior's center (1, 0) and from the data's own solution; the lower objective wins
            a, b, e = information[0, 0], information[0, 1], information[1, 1]
            data_scale, data_shift = solve_floored(a, b, e, vector[0], vector[1], squared_range)
            prior_cost = max(settings.fit_prior_weight, NO_PRIOR) * squared_range
            scale_prior, shift_prior = narrowing * model.fit_prior[n, d, 0], model.fit_prior[n, d, 1]
            centered = solve_with_prior_compiled(a, b, e, vector[0], vector[1], scale_prior, shift_prior, prior_cost,
                                                 settings.fit_prior_dof, settings.fit_prior_linear_beyond, 1.0, 0.0,
                                                 squared_range)
            from_data = solve_with_prior_compiled(a, b, e, vector[0], vector[1], scale_prior, shift_prior,
                                                  prior_cost, settings.fit_prior_dof, settings.fit_prior_linear_beyond,
                                                  data_scale, data_shift, squared_range)
            margin = FIT_START_MARGIN * (abs(centered[2]) + prior_cost)
            best = from_data if from_data[2] < centered[2] - margin else centered
            scale[n, d], shift[n, d] = best[0], best[1]


@compiled_twin
def solve_with_prior_compiled(a, b, e, scale_vector, shift_vector, scale_prior, shift_prior, prior_cost, dof,
                              linear_beyond, scale_start, shift_start, squared_range):
    """(u, v, objective) of one DoF and primitive by FIT_PRIOR_ITERATIONS reweighted solves from a start."""
    low, high = FIT_PRIOR_SCALE_BOUNDS
    # sigma_u^2 = K / P_u on log u, (sigma_v range)^2 = K / P_v on v: one standard deviation costs K
    scale_variance = prior_cost / max(scale_prior, NO_PRIOR)
    shift_variance = prior_cost / max(shift_prior, NO_PRIOR)
    linearized_at = min(max(scale_start, low), high)
    shift_at = shift_start
    scale, shift = scale_start, shift_start
    for _ in range(FIT_PRIOR_ITERATIONS):
        # the weights w(x) = (nu + 1) / (nu + eta(x)) / sqrt(1 + x^2 / c^2) at the last solution
        log_scale = np.log(linearized_at)
        distance, root = huber_distance_compiled(log_scale * log_scale / scale_variance, linear_beyond)
        scale_weight = (dof + 1.0) / ((dof + distance) * root)
        distance, root = huber_distance_compiled(shift_at * shift_at / shift_variance, linear_beyond)
        shift_weight = (dof + 1.0) / ((dof + distance) * root)
        # log u ~ t linearized at u-bar: R_uu += w P_u / u-bar^2, q_u += w P_u / u-bar^2 u-bar (1 - log u-bar);
        # v ~ t: R_vv += w P_v
        prior_information = scale_weight * scale_prior / (linearized_at * linearized_at)
        scale, shift = solve_floored(a + prior_information, b, e + shift_weight * shift_prior,
                                     scale_vector + prior_information * linearized_at * (1.0 - log_scale),
                                     shift_vector, squared_range)
        linearized_at = min(max(scale, low), high)
        shift_at = shift
    log_scale = np.log(linearized_at)
    # theta^T R theta - 2 q^T theta + K (nu + 1) [log(1 + eta(x_u) / nu) + log(1 + eta(x_v) / nu)]
    scale_distance = huber_distance_compiled(log_scale * log_scale / scale_variance, linear_beyond)[0]
    shift_distance = huber_distance_compiled(shift * shift / shift_variance, linear_beyond)[0]
    objective = (a * scale * scale + 2.0 * b * scale * shift + e * shift * shift
                 - 2.0 * (scale_vector * scale + shift_vector * shift)
                 + prior_cost * (dof + 1.0) * (math.log1p(scale_distance / dof) + math.log1p(shift_distance / dof)))
    return scale, shift, objective


@compiled_twin
def huber_distance_compiled(squared, linear_beyond):
    """eta(x) = 2 x^2 / (sqrt(1 + x^2 / c^2) + 1) and sqrt(1 + x^2 / c^2) from x^2; x^2 and 1 where c is at its
    upper end (the quadratic cost)."""
    if linear_beyond >= FIT_PRIOR_QUADRATIC:
        return squared, 1.0
    root = math.sqrt(1.0 + squared / (linear_beyond * linear_beyond))
    return 2.0 * squared / (root + 1.0), root


@compiled_twin
def solve_floored(a, b, e, scale_vector, shift_vector, squared_range):
    """(u, v) = [a b; b e]^-1 (scale_vector, shift_vector) by Cramer's rule, with the floor prior where singular."""
    determinant = a * e - b * b
    if not determinant > SINGULAR_FIT * a * e:
        # The prior theta_0 = (1, 0) with information lambda diag(range^2, 1) where R is singular
        floor = FIT_PRIOR_FLOOR * (1.0 + a / squared_range + e)
        a, e = a + floor * squared_range, e + floor
        scale_vector += floor * squared_range
        determinant = a * e - b * b
    return (e * scale_vector - b * shift_vector) / determinant, (a * shift_vector - b * scale_vector) / determinant
