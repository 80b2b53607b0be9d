"""Eq. 8: every primitive fitted to the observed trajectory by a scale u_n and a shift v_n per DoF.

The fit is a recursive least squares in information form, R theta = q with
theta = (u, v), over the rows b_m (u mu_m + v - w-hat_m) at the centers,
h1 (u E[X_n(t_k)] + v - o) for continuity with the last observation o, and
h2 (u - scale_penalty_target), the soft constraint on u. Each sample adds its
rows weighted by the phase it covers, after forgetting the old ones per
``phase_unit`` of phase. h2 is multiplied by the DoF's range, so that a unit
of scale costs as much as a range of value.

Where R has become numerically singular, det R <= SINGULAR_FIT R_uu R_vv
(forgetting has worn away every row that informs v, as with ``continuity_weight``
0 far past the last center, or the rows are collinear, as for a constant
primitive with a negligible ``scale_penalty``), (u, v) is solved with the
fit's prior added back at FIT_PRIOR_FLOOR of the information it is added to:
theta_0 = (1, 0) with information lambda diag(range^2, 1),
lambda = FIT_PRIOR_FLOOR (1 + R_uu / range^2 + R_vv). The state keeps R as it is.
"""

from __future__ import annotations

import numpy as np

from .twins import compiled_twin

#: R of the fit is singular where det R <= SINGULAR_FIT R_uu R_vv, i.e. where 1 - rho^2 <= SINGULAR_FIT for the
#: correlation rho of u and v (it is 0.003 or more on ordinary input).
SINGULAR_FIT = 1e-12
#: Weight of the prior added back to a singular R, relative to R's own (see the module's docstring).
FIT_PRIOR_FLOOR = 1e-9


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
    # (u, v) = R^-1 q, by Cramer's rule
    information, vector = state.fit_information, state.fit_vector
    a, b, c, d = information[..., 0, 0], information[..., 0, 1], information[..., 1, 0], information[..., 1, 1]
    scale_vector, shift_vector = vector[..., 0], vector[..., 1]
    determinant = a * d - b * c
    regular = determinant > SINGULAR_FIT * a * d
    if not regular.all():
        # The prior theta_0 = (1, 0) with information lambda diag(range^2, 1) where R is singular
        squared_range = model.data_scale ** 2
        floor = np.where(regular, 0.0, FIT_PRIOR_FLOOR * (1.0 + a / squared_range + d))
        a, d = a + floor * squared_range, d + floor
        scale_vector = scale_vector + floor * squared_range
        determinant = a * d - b * c
    scale[:] = (d * scale_vector - b * shift_vector) / determinant
    shift[:] = (a * shift_vector - c * scale_vector) / determinant


@compiled_twin
def fit_scale_shift_compiled(model, settings, state, psi, approach, steps, y, scale, shift):
    """Add this sample's rows to ``state.fit_information``/``fit_vector``; write u_n, v_n (N, D).

    Primitive n's rows are at its own phase: ``psi``, ``approach`` (N, M), its w-hat_n and ``steps`` (N,).
    """
    n_prims, n_dofs = scale.shape
    h1 = settings.continuity_weight ** 2
    for d in range(n_dofs):
        h2 = (settings.scale_penalty * model.data_scale[d]) ** 2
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
            # (u, v) = R^-1 q, by Cramer's rule
            a, b, c, e = information[0, 0], information[0, 1], information[1, 0], information[1, 1]
            scale_vector, shift_vector = vector[0], vector[1]
            determinant = a * e - b * c
            if not determinant > SINGULAR_FIT * a * e:
                # The prior theta_0 = (1, 0) with information lambda diag(range^2, 1) where R is singular
                squared_range = model.data_scale[d] ** 2
                floor = FIT_PRIOR_FLOOR * (1.0 + a / squared_range + e)
                a, e = a + floor * squared_range, e + floor
                scale_vector += floor * squared_range
                determinant = a * e - b * c
            scale[n, d] = (e * scale_vector - b * shift_vector) / determinant
            shift[n, d] = (a * shift_vector - c * scale_vector) / determinant
