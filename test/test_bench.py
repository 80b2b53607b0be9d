"""``promp-predictor bench``: the structure of its report and its FLOP count (no timing is asserted)."""

import contextlib
import io
import json
import math
import re

import numpy as np
import pytest
from conftest import ros_domain_id

from promp_predictor_ros.bench import BenchSettings
from promp_predictor_ros.bench.core_timing import movement_samples, phase_bin_stats, prime_baseline, synthetic_library
from promp_predictor_ros.bench.flops import library_update_flops
from promp_predictor_ros.bench.report import evaluate_targets
from promp_predictor_ros.bench.settings import MOVEMENT_DURATION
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
    settings = BenchSettings.quick()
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
    # Whole movements to phase 1 + overrun = 1.2 in bins of 0.1: 240 samples, 20 per bin.
    for key, row in rows.items():
        if key[0] == "baseline":
            assert "phase_bins" not in row
            continue
        bins = row["phase_bins"]
        assert len(bins) == 12
        assert [b["phase_to"] for b in bins] == pytest.approx([0.1 * (i + 1) for i in range(12)])
        assert bins[0]["phase_from"] == 0 and all(a["phase_to"] == b["phase_from"] for a, b in zip(bins, bins[1:]))
        for phase_bin in bins:
            _check_stats(phase_bin)
            assert phase_bin["updates"] == 20 * settings.repetitions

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

    live = report["library_live"]
    assert (live["kernel"], live["n_dofs"], live["n_primitives"], live["n_basis"]) == ("compiled", *settings.target)
    assert [b["phase_to"] for b in live["phase_bins"]] == pytest.approx([0.1 * (i + 1) for i in range(12)])
    for phase_bin in live["phase_bins"]:
        _check_stats(phase_bin)
        assert phase_bin["updates"] == 20 * settings.repetitions
        # the process's CPU time of the same calls: positive, its p99 at least its median
        assert 0 < phase_bin["cpu_median_us"] <= phase_bin["cpu_p99_us"]

    names = [t["target"] for t in report["targets"]]
    assert len(names) == 9, names
    assert all(isinstance(t["passed"], bool) for t in report["targets"])
    live_targets = {t["limit"]: t for t in report["targets"] if t["target"].startswith("library fed by time")}
    assert live_targets["<= 200 us"]["measured"] == max(b["median_us"] for b in live["phase_bins"])
    assert live_targets["<= 500 us"]["measured"] == max(b["p99_us"] for b in live["phase_bins"])
    targets = {t["limit"]: t for t in report["targets"]
               if t["target"].startswith("library") and not t["target"].startswith("library fed by time")}
    assert set(targets) == {"<= 1.1x", "<= 200 us", "<= 500 us"}
    at_phase = {int(k): s["median_us"] for k, s in report["library_at_phase"]["checkpoints"].items()}
    assert targets["<= 1.1x"]["measured"] == pytest.approx(at_phase[200] / at_phase[20])
    assert targets["<= 200 us"]["measured"] == max(b["median_us"] for b in library_row["phase_bins"])
    assert targets["<= 500 us"]["measured"] == max(b["p99_us"] for b in library_row["phase_bins"])
    assert flops["measured_median_us"] == targets["<= 200 us"]["measured"]


def test_quick_report_prints_the_tables_and_a_verdict_per_target(quick_report):
    report, output = quick_report
    assert "per-update latency" in output and "mp 0.9.1" in output and "GFLOP/s" in output
    assert "library (compiled)" in output and "library (numpy)" in output and "at phase 0.5" in output
    assert "library per phase bin" in output and "(1.1, 1.2]" in output and "worst phase bin" in output
    assert "fed by time as the node feeds it" in output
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
    counted = library_update_flops(d, n, m, t)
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
    library, _, movement = synthetic_library(2, 3, 8, seed=1)
    phases, values = movement_samples(movement, 40)
    fed = make_predictor("baseline", library)
    for phase, y in zip(phases[:30], values[:30]):
        fed.update(phase, y)
    primed = make_predictor("baseline", library)
    prime_baseline(primed, phases[:30], values[:30])
    expected, got = fed.update(phases[30], values[30]), primed.update(phases[30], values[30])
    assert got.n_observations == expected.n_observations == 31
    np.testing.assert_allclose(got.mean, expected.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.variance, expected.variance, rtol=0, atol=1e-12)


def test_synthetic_movement_reaches_phase_one_at_its_last_sample():
    library, demos, movement = synthetic_library(3, 2, 10, seed=0)
    assert library.names == ("primitive0", "primitive1", "primitive2")
    assert library.n_dofs == 2 and library.basis.n_basis == 10
    assert library.duration == pytest.approx(MOVEMENT_DURATION)
    phases, values = movement_samples(movement, 2000)
    assert phases[99] == pytest.approx(0.05) and phases[-1] == 1.0
    assert values.shape == (2000, 2) and np.all(np.isfinite(values))


def test_phase_bins_hold_the_updates_of_their_phases_over_every_movement():
    phases, _ = movement_samples(lambda z: np.zeros((len(z), 1)), 20, 24)     # to phase 1.2
    assert phases[-1] == pytest.approx(1.2)
    # Two movements; every update of bin j takes j + 1 us in the first and 100 (j + 1) us in the second.
    step = 1000 * (np.arange(24) // 2 + 1)
    bins = phase_bin_stats(np.stack([step, 100 * step]), phases, 12)
    assert [b["phase_from"] for b in bins] == pytest.approx([0.1 * j for j in range(12)])
    assert [b["phase_to"] for b in bins] == pytest.approx([0.1 * (j + 1) for j in range(12)])
    assert [b["updates"] for b in bins] == [4] * 12
    assert [b["median_us"] for b in bins] == pytest.approx([50.5 * (j + 1) for j in range(12)])
    assert [b["p99_us"] for b in bins] == pytest.approx([100.0 * (j + 1) for j in range(12)])


def _stats(median, p99=None):
    return {"median_us": median, "p99_us": 2 * median if p99 is None else p99, "updates": 10}


def _results(at_phase, bin_medians, bin_p99s=None):
    """A run's results holding only the library method at the target sizes."""
    settings = BenchSettings.quick(node_seconds=0)
    bins = [{"phase_from": 0.1 * j, "phase_to": 0.1 * (j + 1),
             **_stats(median, None if bin_p99s is None else bin_p99s[j])} for j, median in enumerate(bin_medians)]
    row = {"method": "library", "kernel": "compiled", "n_dofs": 7, "n_primitives": 5, "n_basis": 25,
           "checkpoints": {str(k): _stats(50.0) for k in settings.checkpoints}, "phase_bins": bins}
    results = {"library_kernel": "compiled", "latency": [row],
               "library_at_phase": {"phase": 0.5, "checkpoints": {str(k): _stats(v) for k, v in at_phase.items()}}}
    return evaluate_targets(results, settings)


def test_flat_in_samples_seen_compares_the_last_checkpoint_with_the_first_at_one_phase():
    flat, = (t for t in _results({20: 100.0, 100: 300.0, 200: 109.0}, [50.0] * 12) if "flat" in t["target"])
    assert flat["passed"] and flat["value"] == "1.09x" and "k=200 / after k=20" in flat["target"]
    flat, = (t for t in _results({20: 100.0, 100: 100.0, 200: 111.0}, [50.0] * 12) if "flat" in t["target"])
    assert not flat["passed"] and flat["value"] == "1.11x"


def test_the_worst_phase_bin_of_a_movement_is_held_to_the_budget():
    # Every checkpoint's window is 50 us; the overrun bin (1.1, 1.2] is over the median budget, another
    # bin over the p99 one.
    medians = [50.0] * 11 + [201.0]
    p99s = [100.0] * 12
    p99s[3] = 501.0
    targets = {t["limit"]: t for t in _results({20: 1.0, 100: 1.0, 200: 1.0}, medians, p99s)}
    median, p99 = targets["<= 200 us"], targets["<= 500 us"]
    assert not median["passed"] and median["value"] == "201 us" and "(1.1, 1.2]" in median["target"]
    assert not p99["passed"] and p99["value"] == "501 us" and "(0.3, 0.4]" in p99["target"]
    targets = {t["limit"]: t for t in _results({20: 1.0, 100: 1.0, 200: 1.0}, [200.0] * 12, [500.0] * 12)}
    assert targets["<= 200 us"]["passed"] and targets["<= 500 us"]["passed"]
