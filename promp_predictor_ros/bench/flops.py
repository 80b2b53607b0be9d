"""The FLOP model of one library update, counted from the matrix sizes, and the dense matmul rate of this machine."""

from __future__ import annotations

import time

import numpy as np


def library_update_flops(n_dofs: int, n_primitives: int, n_basis: int, horizon: int) -> dict:
    """FLOPs of one library update as the compiled kernel does it.

    Counted from the sizes at the end of a movement, the most expensive update:
    Eq. 15 conditions on the centers already reached (c_m <= t_k) and the last
    observation, K = M + 1 via-points once every center is reached (fewer
    earlier). A product of (a, b) and (b, c) is 2abc FLOPs, a multiply-add 2.
    The via-point rows at the centers come from the precomputed Psi_c Sigma_n
    and Psi_c Sigma_n Psi_c^T (a sum over primitives), the psi row from
    Sigma_f; the factorization is a Cholesky (K^3 / 3) and a forward
    substitution on the M cross columns and the residual (K^2 (M + 1)); the
    horizon variance is the product of the (T, M (M + 1) / 2) basis-pair
    products with the packed covariances. Element-wise work on (N, D, M)
    arrays and smaller (the fit of Eq. 8, the likelihoods of Eq. 11) is left out.

    Returns
    -------
    dict of str to int
        FLOPs per operation, and ``total``.
    """
    d, n, m, t = n_dofs, n_primitives, n_basis, horizon
    k = m + 1
    terms = {
        "rls_gain (P psi)": 2 * m * m,
        "rls_covariance (P - g p^T)": 2 * m * m,
        "target_values (w_hat Psi_c^T)": 2 * d * m * m,
        "blend_covariance (sum_n c_nd Sigma_nd)": 2 * n * d * m * m,
        "cross (sum_n c_nd Psi_c Sigma_nd; psi Sigma_f)": 2 * d * (n * (k - 1) * m + m * m),
        "innovation (sum_n c_nd Psi_c Sigma_nd Psi_c^T; psi row)": 2 * d * (n * (k - 1) ** 2 + k * m),
        "solve (Cholesky, forward substitution)": d * (round(k ** 3 / 3) + k * k * (m + 1)),
        "posterior_covariance (A^T A)": 2 * d * k * m * m,
        "horizon_mean (Psi_h w^T)": 2 * t * m * d,
        "horizon_variance (pairs @ packed Sigma)": 2 * t * (m * (m + 1) // 2) * d,
    }
    terms["total"] = sum(terms.values())
    return terms


def _best_seconds(function, repeats: int) -> float:
    function()
    best = np.inf
    for _ in range(repeats):
        begin = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - begin)
    return best


def dense_matmul_rates(n_dofs: int, n_basis: int, horizon: int, large: int = 512) -> dict:
    """Achieved GFLOP/s of numpy matmuls: a large square one and one of the update's size.

    The second is the update's largest product, the (T, M (M + 1) / 2)
    basis-pair products times the packed (M (M + 1) / 2, D) covariances of the
    horizon variance, timed in batches of about 5 MFLOP (at least 10
    products). Each rate is the best of 5 runs.
    """
    rng = np.random.default_rng(0)
    a, b = rng.random((large, large)), rng.random((large, large))
    large_rate = 2 * large ** 3 / _best_seconds(lambda: a @ b, 5) / 1e9
    n_pairs = n_basis * (n_basis + 1) // 2
    pairs, packed = rng.random((horizon, n_pairs)), rng.random((n_pairs, n_dofs))
    flops = 2 * horizon * n_pairs * n_dofs
    repeats = max(10, int(5e6 / max(flops, 1)))

    def batch():
        for _ in range(repeats):
            pairs @ packed

    small_rate = repeats * flops / _best_seconds(batch, 5) / 1e9
    return {f"square_{large}": large_rate, "update_sized": small_rate}


def flop_report(n_dofs: int, n_primitives: int, n_basis: int, horizon: int,
                measured_median_us: float | None = None) -> dict:
    """The FLOP count of one library update at these sizes and what it costs as dense matmuls.

    With ``measured_median_us`` (the measured median of the most expensive
    updates) also the rate achieved and how far it is from the dense one.
    """
    terms = library_update_flops(n_dofs, n_primitives, n_basis, horizon)
    rates = dense_matmul_rates(n_dofs, n_basis, horizon)
    report = {"n_dofs": n_dofs, "n_primitives": n_primitives, "n_basis": n_basis, "horizon": horizon,
              "via_points": n_basis + 1, "flops": terms, "dense_gflops": rates,
              "dense_time_us": {name: terms["total"] / (rate * 1e9) * 1e6 for name, rate in rates.items()}}
    if measured_median_us is not None:
        report["measured_median_us"] = measured_median_us
        report["achieved_gflops"] = terms["total"] / (measured_median_us * 1e-6) / 1e9
        report["slowdown_vs_dense"] = {name: measured_median_us / t for name, t in report["dense_time_us"].items()}
    return report
