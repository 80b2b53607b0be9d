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
log u ~ N(0, sigma_u^2) (0.5x and 2x equally plausible) and v ~ N(0, (sigma_v
range)^2), with the information ``model.fit_prior`` (N, D, 2): P_u on log u and
P_v on v (:mod:`.model`). The log-normal term is solved by Gauss-Newton: at a
point u-bar, log u ~ log u-bar + (u - u-bar) / u-bar is the row
sqrt(P_u) / u-bar (u - u-bar (1 - log u-bar)); FIT_PRIOR_ITERATIONS solves,
the first linearized at u-bar = 1, each next one at the last solution (kept
within FIT_PRIOR_SCALE_BOUNDS, the log-normal density being 0 at u <= 0).

Where R + prior has become numerically singular, det <= SINGULAR_FIT a d
(forgetting has worn away every row that informs v and the prior is off or
negligible, or the rows are collinear, as for a constant primitive with a
negligible ``scale_penalty``), (u, v) is solved with a floor prior added back
at FIT_PRIOR_FLOOR of the information it is added to: theta_0 = (1, 0) with
information lambda diag(range^2, 1), lambda = FIT_PRIOR_FLOOR (1 + a / range^2 + d).
The state keeps R as it is.
"""

from __future__ import annotations

import numpy as np

from .twins import compiled_twin

#: R of the fit is singular where det R <= SINGULAR_FIT R_uu R_vv, i.e. where 1 - rho^2 <= SINGULAR_FIT for the
#: correlation rho of u and v (it is 0.003 or more on ordinary input).
SINGULAR_FIT = 1e-12
#: Weight of the prior added back to a singular R, relative to R's own (see the module's docstring).
FIT_PRIOR_FLOOR = 1e-9
#: Gauss-Newton solves of the log-normal prior on u per sample. They converge linearly: on the test of
#: test_core_equations.py the 4th leaves u 1e-5 off the minimum, the 8th 1e-8.
FIT_PRIOR_ITERATIONS = 8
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
    # The prior, not forgotten: v ~ N(0, 1 / P_v) adds P_v to R_vv (and 0 to q_v)
    scale_prior, shift_prior = model.fit_prior[..., 0], model.fit_prior[..., 1]
    b, c = information[..., 0, 1], information[..., 1, 0]
    d = information[..., 1, 1] + shift_prior
    shift_vector = vector[..., 1]
    low, high = FIT_PRIOR_SCALE_BOUNDS
    linearized_at = np.ones_like(scale)
    for _ in range(FIT_PRIOR_ITERATIONS):
        # log u ~ N(0, 1 / P_u) linearized at u-bar: R_uu += P_u / u-bar^2, q_u += P_u / u-bar^2 u-bar (1 - log u-bar)
        prior_information = scale_prior / linearized_at ** 2
        a = information[..., 0, 0] + prior_information
        scale_vector = vector[..., 0] + prior_information * linearized_at * (1.0 - np.log(linearized_at))
        scale[:], shift[:] = solve_scale_shift(model, a, b, c, d, scale_vector, shift_vector)
        linearized_at = np.clip(scale, low, high)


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
    low, high = FIT_PRIOR_SCALE_BOUNDS
    for d in range(n_dofs):
        h2 = (settings.scale_penalty * model.data_scale[d]) ** 2
        squared_range = model.data_scale[d] ** 2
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
            # The prior, not forgotten: v ~ N(0, 1 / P_v) adds P_v to R_vv (and 0 to q_v)
            scale_prior, shift_prior = model.fit_prior[n, d, 0], model.fit_prior[n, d, 1]
            b, c = information[0, 1], information[1, 0]
            e = information[1, 1] + shift_prior
            shift_vector = vector[1]
            linearized_at = 1.0
            for _ in range(FIT_PRIOR_ITERATIONS):
                # log u ~ N(0, 1 / P_u) linearized at u-bar: R_uu += P_u / u-bar^2,
                # q_u += P_u / u-bar^2 u-bar (1 - log u-bar)
                prior_information = scale_prior / (linearized_at * linearized_at)
                a = information[0, 0] + prior_information
                scale_vector = vector[0] + prior_information * linearized_at * (1.0 - np.log(linearized_at))
                # (u, v) = R^-1 q, by Cramer's rule
                determinant = a * e - b * c
                floored_e = e
                if not determinant > SINGULAR_FIT * a * e:
                    # The prior theta_0 = (1, 0) with information lambda diag(range^2, 1) where R is singular
                    floor = FIT_PRIOR_FLOOR * (1.0 + a / squared_range + e)
                    a, floored_e = a + floor * squared_range, e + floor
                    scale_vector += floor * squared_range
                    determinant = a * floored_e - b * c
                scale[n, d] = (floored_e * scale_vector - b * shift_vector) / determinant
                shift[n, d] = (a * shift_vector - c * scale_vector) / determinant
                linearized_at = min(max(scale[n, d], low), high)
