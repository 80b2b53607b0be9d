"""``promp-predictor bench``: the structure of its report and its FLOP count (no timing is asserted)."""

import contextlib
import io
import json
import math
import re

import numpy as np
import pytest
from conftest import ros_domain_id

from promp_predictor_ros import bench
from promp_predictor_ros.cli import main
from promp_predictor_ros.core import make_predictor


def _positive(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def _check_stats(stats):
    assert _positive(stats["median_us"]) and _positive(stats["p99_us"]), stats
    assert stats["p99_us"] >= stats["median_us"]
    assert isinstance(stats["updates"], int) and stats["updates"] >= 1


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        # Its own domain, clear of the 1..100 of the other DDS tests.
        status = main(["bench", "--quick", "--json", str(out), "--node-seconds", "1",
                       "--domain-id", str(100 + ros_domain_id())])
    assert status == 0
    return json.loads(out.read_text()), printed.getvalue()


def test_quick_report_has_every_section_with_finite_positive_numbers(quick_report):
    report, _ = quick_report
    settings = bench.BenchSettings.quick()
    assert report["machine"]["cores"] >= 1 and report["machine"]["cpu"]
    assert report["machine"]["blas"], "threadpoolctl saw no BLAS"
    assert all(b["num_threads"] == 1 for b in report["machine"]["blas"] if b["user_api"] == "blas")

    assert report["library_kernel"] == "compiled"
    rows = {(r["method"], r["kernel"], r["n_dofs"], r["n_primitives"], r["n_basis"]): r for r in report["latency"]}
    expected = {(method, kernel, d, n, m) for method, kernel in (("library", "compiled"), ("baseline", "numpy"))
                for d in settings.dofs for n in settings.primitives for m in settings.basis_sizes}
    expected.add(("library", "numpy", *settings.target))      # the numpy fallback at the target sizes
    assert set(rows) == expected
    for row in rows.values():
        assert sorted(int(k) for k in row["checkpoints"]) == list(settings.checkpoints)
        for stats in row["checkpoints"].values():
            _check_stats(stats)
            assert _positive(stats["cpu_median_us"])
    library_row = rows[("library", "compiled", *settings.target)]
    assert library_row["checkpoints"]["200"]["updates"] == settings.window * settings.repetitions

    at_phase = report["library_at_phase"]
    assert at_phase["phase"] == 0.5 and at_phase["kernel"] == "compiled"
    assert sorted(int(k) for k in at_phase["checkpoints"]) == list(settings.checkpoints)
    for k, stats in at_phase["checkpoints"].items():
        _check_stats(stats)
        assert stats["updates"] >= 400 and stats["updates"] % (int(k) // 10) == 0

    peer = report["movement_primitives"]
    assert peer["version"] == "0.9.1" and (peer["n_dofs"], peer["n_basis"]) == (7, 25)
    for stats in peer["latency"].values():
        _check_stats(stats)

    flops = report["flops"]
    terms = dict(flops["flops"])
    total = terms.pop("total")
    assert total == sum(terms.values()) and all(v > 0 for v in terms.values())
    assert all(_positive(rate) for rate in flops["dense_gflops"].values())
    assert all(_positive(t) for t in flops["dense_time_us"].values())
    assert _positive(flops["measured_median_us"]) and _positive(flops["achieved_gflops"])

    node = report["node"]
    assert "error" not in node, node
    assert node["sent"] == 1000
    assert node["received_by_node"] >= node["processed"] >= 1
    assert node["dropped"] == node["sent"] - node["processed"]
    assert node["predictions_received"] >= 1
    _check_stats(node["latency_mean"])
    assert 0 < node["node_cpu_percent"] < 100 * report["machine"]["cores"]
    published = node["stamp_to_publish"]
    assert published["periods"] >= 1 and node["kernel"] == "compiled"
    assert 0 < published["median_ms"] <= published["worst_p99_ms"] <= published["max_ms"]

    names = [t["target"] for t in report["targets"]]
    assert len(names) == 8, names
    assert all(isinstance(t["passed"], bool) for t in report["targets"])


def test_quick_report_prints_the_tables_and_a_verdict_per_target(quick_report):
    report, output = quick_report
    assert "per-update latency" in output and "mp 0.9.1" in output and "GFLOP/s" in output
    assert "library (compiled)" in output and "library (numpy)" in output and "at phase 0.5" in output
    verdicts = re.findall(r"^\s+(PASS|FAIL)\s", output, flags=re.MULTILINE)
    assert verdicts == ["PASS" if t["passed"] else "FAIL" for t in report["targets"]]


@pytest.mark.parametrize("argv, message", [
    (["--node-seconds", "-1"], "--node-seconds must be a finite number >= 0, got -1"),
    (["--node-seconds", "nan"], "--node-seconds must be a finite number >= 0, got nan"),
    (["--node-seconds", "inf"], "--node-seconds must be a finite number >= 0, got inf"),
    (["--blas-threads", "-1"], "--blas-threads must be >= 0, got -1"),
    (["--domain-id", "233"], "--domain-id must be in [0, 232], got 233"),
    (["--seed", "-1"], "--seed must be >= 0, got -1"),
])
def test_bad_arguments_exit_2_with_one_line_before_anything_runs(capsys, argv, message):
    assert main(["bench", "--quick", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.err.strip() == f"promp-predictor: error: {message}"
    assert captured.out == ""                          # nothing was measured


def _numpy_flops(subscripts, *shapes) -> int:
    """numpy's own FLOP count of a two-operand contraction (einsum_path's naive count)."""
    _, text = np.einsum_path(subscripts, *(np.ones(shape) for shape in shapes), optimize=False)
    return round(float(re.search(r"Naive FLOP count:\s+(\S+)", text).group(1)))


def test_flop_count_matches_an_independent_count_for_a_tiny_case():
    d, n, m, t = 2, 3, 4, 5
    k = m + 1
    pairs = m * (m + 1) // 2
    counted = bench.library_update_flops(d, n, m, t)
    independent = {
        "rls_gain (P psi)": _numpy_flops("mj,j->m", (m, m), (m,)),
        "rls_covariance (P - g p^T)": _numpy_flops("m,j->mj", (m,), (m,)) + m * m,   # outer, then subtract
        "target_values (w_hat Psi_c^T)": _numpy_flops("dm,jm->dj", (d, m), (m, m)),
        "blend_covariance (sum_n c_nd Sigma_nd)": _numpy_flops("nd,ndmj->dmj", (n, d), (n, d, m, m)),
        # K - 1 = 4 center rows summed over primitives, plus psi Sigma_f.
        "cross (sum_n c_nd Psi_c Sigma_nd; psi Sigma_f)": (_numpy_flops("nd,ndkj->dkj", (n, d), (n, d, k - 1, m))
                                                          + _numpy_flops("m,dmj->dj", (m,), (d, m, m))),
        "innovation (sum_n c_nd Psi_c Sigma_nd Psi_c^T; psi row)": (
            _numpy_flops("nd,ndkj->dkj", (n, d), (n, d, k - 1, k - 1)) + _numpy_flops("dkm,m->dk", (d, k, m), (m,))),
        # Cholesky of 5 x 5: round(125 / 3) = 42; forward substitution of 5 columns: 25 * 5; two DoFs.
        "solve (Cholesky, forward substitution)": 2 * (42 + 125),
        "posterior_covariance (A^T A)": _numpy_flops("dkm,dkj->dmj", (d, k, m), (d, k, m)),
        "horizon_mean (Psi_h w^T)": _numpy_flops("tm,dm->td", (t, m), (d, m)),
        "horizon_variance (pairs @ packed Sigma)": _numpy_flops("tp,pd->td", (t, pairs), (pairs, d)),
    }
    assert {name: counted[name] for name in independent} == independent
    assert counted["total"] == sum(independent.values())
    assert set(counted) == {*independent, "total"}


def test_primed_baseline_predicts_as_one_fed_sample_by_sample():
    library, _, movement = bench.synthetic_library(2, 3, 8, seed=1)
    phases, values = bench.movement_samples(movement, 40)
    fed = make_predictor("baseline", library)
    for phase, y in zip(phases[:30], values[:30]):
        fed.update(phase, y)
    primed = make_predictor("baseline", library)
    bench.prime_baseline(primed, phases[:30], values[:30])
    expected, got = fed.update(phases[30], values[30]), primed.update(phases[30], values[30])
    assert got.n_observations == expected.n_observations == 31
    np.testing.assert_allclose(got.mean, expected.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.variance, expected.variance, rtol=0, atol=1e-12)


def test_synthetic_movement_reaches_phase_one_at_its_last_sample():
    library, demos, movement = bench.synthetic_library(3, 2, 10, seed=0)
    assert library.names == ("primitive0", "primitive1", "primitive2")
    assert library.n_dofs == 2 and library.basis.n_basis == 10
    assert library.duration == pytest.approx(bench.MOVEMENT_DURATION)
    phases, values = bench.movement_samples(movement, 2000)
    assert phases[99] == pytest.approx(0.05) and phases[-1] == 1.0
    assert values.shape == (2000, 2) and np.all(np.isfinite(values))
