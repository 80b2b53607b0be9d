"""The generated benchmark ``benchmark synthetic``: its libraries, transforms, split, scores and command."""

import json
from pathlib import Path

import numpy as np
import pytest

from promp_predictor_ros import cli, synthetic
from promp_predictor_ros.cli_support import load_params_file
from promp_predictor_ros.core import METHODS, make_predictor
from promp_predictor_ros.core.evaluation import evaluate_trajectory, observed_index
from promp_predictor_ros.synthetic import (
    CONVERGENCE_TRANSFORMS,
    FRACTIONS,
    LIBRARIES,
    N_SAMPLES,
    SCORES,
    TRANSFORMS,
    Family,
    Split,
    build_cases,
    case_seed,
    draw_weights,
    paper_library,
    run_benchmark,
    split_libraries,
    true_scale_shift,
)

PHASE = np.linspace(0.0, 1.0, N_SAMPLES)
ROOT = Path(__file__).resolve().parent.parent
TRANSFORM = {t.name: t for t in TRANSFORMS}


@pytest.fixture(scope="module")
def tune_libraries():
    return split_libraries(Split.TUNE)


@pytest.fixture(scope="module")
def tune_cases(tune_libraries):
    return {name: build_cases(Split.TUNE, name, library, n_cases=2) for name, library in tune_libraries.items()}


def _draw(library, weights, phase=PHASE):
    return library.basis(phase) @ weights.T


def test_libraries_cover_one_and_three_dofs_and_two_to_six_primitives(tune_libraries):
    shapes = {name: (library.n_dofs, len(library)) for name, library in tune_libraries.items()}
    assert shapes == {"paper_1d": (1, 2), "bumps_3d": (3, 4), "varied_3d": (3, 6)}


def test_the_varied_library_learns_its_amplitude_spread_and_the_other_does_not(tune_libraries):
    """Demos that differ by a gain give Sigma_w a large variance along the mean: the spread of the
    draws' own scale (least squares on the mean) is wide in varied_3d and narrow in bumps_3d."""
    rng = np.random.default_rng(5)
    spreads = {}
    for name in ("bumps_3d", "varied_3d"):
        library = tune_libraries[name]
        for n, promp in enumerate(library.primitives):
            mean, _ = promp.trajectory(library.basis, PHASE)
            scales = [np.sum(_draw(library, draw_weights(library, n, rng)) * mean) / np.sum(mean * mean)
                      for _ in range(100)]
            spreads.setdefault(name, []).append(np.std(np.log(scales)))
    assert min(spreads["varied_3d"]) > max(spreads["bumps_3d"])
    assert np.mean(spreads["varied_3d"]) > 3 * np.mean(spreads["bumps_3d"])


@pytest.mark.parametrize("library_name", list(LIBRARIES))
def test_every_transform_does_what_it_says(tune_libraries, tune_cases, library_name):
    library = tune_libraries[library_name]
    value_range = library.data_scale()
    for case in tune_cases[library_name]:
        transform = case.transform
        draw = _draw(library, case.weights[0])
        if transform.family == Family.IN_LIBRARY:
            np.testing.assert_array_equal(case.values, draw)
        elif transform.family == Family.NOISE:
            np.testing.assert_allclose(case.clean, draw, rtol=0, atol=1e-12)
            residual_std = np.std(case.values - draw, axis=0) / value_range
            np.testing.assert_allclose(residual_std, transform.noise, rtol=0.3)
        elif transform.family == Family.SCALE:
            np.testing.assert_allclose(case.values, transform.scale * draw, rtol=1e-12, atol=1e-12)
        elif transform.family == Family.SHIFT:
            np.testing.assert_allclose(case.values - draw, np.broadcast_to(transform.shift * value_range, draw.shape),
                                       rtol=1e-12, atol=1e-12)
        elif transform.family == Family.SCALE_SHIFT:
            np.testing.assert_allclose(case.values, transform.scale * draw + transform.shift * value_range,
                                       rtol=1e-12, atol=1e-12)
        elif transform.family == Family.WARP:
            warped = _draw(library, case.weights[0], PHASE ** transform.warp)
            np.testing.assert_allclose(case.values, warped, rtol=1e-12, atol=1e-12)
            assert np.max(np.abs(case.values - draw)) > 0.05 * value_range.max()
            np.testing.assert_allclose(case.values[[0, -1]], draw[[0, -1]], atol=1e-12)   # same ends
        elif transform.family == Family.MIXTURE:
            assert case.other is not None and case.other != case.primitive
            other = _draw(library, case.weights[1])
            np.testing.assert_allclose(case.values, transform.mixture * draw + (1 - transform.mixture) * other,
                                       rtol=1e-12, atol=1e-12)
        else:
            pytest.fail(f"no check for family {transform.family}")
        assert case.values.shape == (N_SAMPLES, library.n_dofs)
        assert (case.other is None) == (transform.family != Family.MIXTURE)


def test_every_family_has_its_transforms():
    by_family = {family: [t for t in TRANSFORMS if t.family == family] for family in Family}
    assert sorted(t.scale for t in by_family[Family.SCALE]) == [0.5, 0.75, 1.5, 2.0]
    assert sorted(t.shift for t in by_family[Family.SHIFT]) == [-1.0, -0.5, 0.5, 1.0]
    assert sorted(t.noise for t in by_family[Family.NOISE]) == [0.01, 0.03]
    assert all(by_family[family] for family in Family)
    assert len({t.name for t in TRANSFORMS}) == len(TRANSFORMS)


def test_draws_come_from_the_primitives_distribution_not_its_mean(tune_libraries):
    library = tune_libraries["bumps_3d"]
    promp = library.primitives[1]
    rng = np.random.default_rng(0)
    weights = np.array([draw_weights(library, 1, rng).reshape(-1) for _ in range(2000)])
    std = np.sqrt(np.diag(promp.covariance))
    assert np.all(np.abs(weights.mean(axis=0) - promp.mean.reshape(-1)) < 5 * std / np.sqrt(len(weights)))
    np.testing.assert_allclose(weights.std(axis=0), std, rtol=0.1)
    sample_covariance = np.cov(weights, rowvar=False)
    assert np.abs(sample_covariance - promp.covariance).max() < 0.1 * np.abs(promp.covariance).max()


def test_cases_are_deterministic_and_every_case_draws_afresh(tune_libraries, tune_cases):
    again = build_cases(Split.TUNE, "paper_1d", tune_libraries["paper_1d"], n_cases=2)
    for first, second in zip(tune_cases["paper_1d"], again):
        assert first.name == second.name and first.seed == second.seed
        np.testing.assert_array_equal(first.values, second.values)
    draws = [case.weights[0] for case in tune_cases["paper_1d"]]
    assert all(not np.array_equal(a, b) for i, a in enumerate(draws) for b in draws[i + 1:])


def test_splits_share_no_library_seed_case_or_draw(tune_libraries, tune_cases):
    held_libraries = split_libraries(Split.HELD_OUT)
    held_cases = {name: build_cases(Split.HELD_OUT, name, library, n_cases=2)
                  for name, library in held_libraries.items()}
    tune_all = [case for cases in tune_cases.values() for case in cases]
    held_all = [case for cases in held_cases.values() for case in cases]
    tune_seeds, held_seeds = {c.seed for c in tune_all}, {c.seed for c in held_all}
    assert len(tune_seeds) == len(tune_all) and len(held_seeds) == len(held_all)
    assert not tune_seeds & held_seeds
    for name in LIBRARIES:
        assert not np.allclose(tune_libraries[name].stacked_means(), held_libraries[name].stacked_means())
    tune_values = {case.values.tobytes() for case in tune_all}
    assert not any(case.values.tobytes() in tune_values for case in held_all)
    assert synthetic.LIBRARY_SEEDS[Split.TUNE] != synthetic.LIBRARY_SEEDS[Split.HELD_OUT]


def test_case_seeds_are_distinct_over_every_index_in_range():
    seeds = {case_seed(split, lib, t, k) for split in Split for lib in range(len(LIBRARIES))
             for t in range(len(TRANSFORMS)) for k in (0, 1, synthetic.MAX_CASES - 1)}
    assert len(seeds) == len(Split) * len(LIBRARIES) * len(TRANSFORMS) * 3
    with pytest.raises(ValueError, match="case index must be in"):
        case_seed(Split.TUNE, 0, 0, synthetic.MAX_CASES)


def test_true_scale_and_shift_of_a_transformed_draw_follow_the_transform(tune_libraries, tune_cases):
    """For s x + b: s (u0, v0) + (0, b), (u0, v0) being the draw's own least-squares scale and shift."""
    library = tune_libraries["bumps_3d"]
    case = next(c for c in tune_cases["bumps_3d"] if c.transform.name == "scale_1.5_shift_+0.5")
    draw_case = synthetic.make_case("draw", "bumps_3d", library, TRANSFORM["in_library"], case.seed, case.primitive)
    np.testing.assert_array_equal(draw_case.weights[0], case.weights[0])
    own_scale, own_shift = true_scale_shift(draw_case, library)
    scale, shift = true_scale_shift(case, library)
    np.testing.assert_allclose(scale, 1.5 * own_scale, rtol=1e-9)
    np.testing.assert_allclose(shift, 1.5 * own_shift + 0.5 * library.data_scale(), rtol=1e-9, atol=1e-9)
    mean, _ = library.primitives[case.primitive].trajectory(library.basis, PHASE)
    fit = scale * mean + shift
    assert np.linalg.norm(case.clean - fit) <= np.linalg.norm(case.clean - (scale * 1.01) * mean - shift)


# ------------------------------------------------------------------ the benchmark run
@pytest.fixture(scope="module")
def small_report():
    return run_benchmark(Split.TUNE, n_cases=2, libraries=("paper_1d",), progress=False)


def test_report_numbers_equal_an_independent_recomputation(small_report):
    library = paper_library(synthetic.LIBRARY_SEEDS[Split.TUNE])
    cases = [c for c in build_cases(Split.TUNE, "paper_1d", library, n_cases=2) if c.transform.name == "scale_2"]
    records = {r["name"]: r for r in small_report["cases"] if r["transform"] == "scale_2"}
    assert sorted(records) == sorted(c.name for c in cases)
    errors = {}
    for case in cases:
        record = records[case.name]
        assert record["seed"] == case.seed and record["primitive"] == library.names[case.primitive]
        for method in METHODS:
            expected = evaluate_trajectory(make_predictor(method, library), case.values, FRACTIONS)
            for metric in ("mean_distance", "mahalanobis"):
                np.testing.assert_allclose(record["errors"][method][metric], expected[metric], rtol=1e-12)
            errors.setdefault(method, []).append(expected["mean_distance"])
        np.testing.assert_allclose(record["ratio"], np.divide(*[errors[m][-1] for m in ("library", "baseline")]),
                                   rtol=1e-12)

        # The fitted scale and shift and the band coverage at 50 % observed, from a predictor fed by hand.
        predictor = make_predictor("library", library)
        stop = observed_index(N_SAMPLES, 0.5)
        for k in range(stop + 1):
            prediction = predictor.update(PHASE[k], case.values[k])
        np.testing.assert_allclose(record["fit"]["scale"][1], prediction.scale[case.primitive], rtol=1e-12)
        np.testing.assert_allclose(record["fit"]["shift"][1], prediction.shift[case.primitive], rtol=1e-12)
        later = PHASE > PHASE[stop]
        mean, variance = prediction.evaluate(PHASE[later])
        inside = np.abs(case.values[later] - mean) <= 2.0 * np.sqrt(variance)
        assert record["errors"]["library"]["coverage_2sd"][1] == pytest.approx(inside.mean())

    group = small_report["groups"]["paper_1d"]["scale_2"]
    assert group["cases"] == 2
    for method in METHODS:
        np.testing.assert_allclose(group[method]["mean_distance"], np.mean(errors[method], axis=0), rtol=1e-12)
    ratios = np.divide(errors["library"], errors["baseline"])
    np.testing.assert_allclose(group["ratio"], np.mean(errors["library"], axis=0) / np.mean(errors["baseline"], axis=0))
    np.testing.assert_allclose(group["geometric_mean_ratio"], np.sqrt(ratios[0] * ratios[1]), rtol=1e-12)
    for f, worst in enumerate(group["worst"]):
        assert worst["ratio"] == pytest.approx(ratios[:, f].max())
        assert worst["case"] == cases[int(np.argmax(ratios[:, f]))].name


def test_summary_counts_and_splits_the_cases(small_report):
    records = small_report["cases"]
    summary = small_report["summary"]
    assert set(summary) == {"paper_1d", "all"} and summary["all"]["cases"] == len(records) == 2 * len(TRANSFORMS)
    ratios = np.array([r["ratio"] for r in records])
    assert summary["all"]["cases_over_limit"] == np.sum(ratios > synthetic.RATIO_LIMIT, axis=0).tolist()
    in_library = [r["ratio"] for r in records
                  if TRANSFORM[r["transform"]].family in (Family.IN_LIBRARY, Family.NOISE)]
    assert len(in_library) == 6
    np.testing.assert_allclose(summary["all"]["in_library_geometric_mean_ratio"],
                               np.exp(np.mean(np.log(in_library), axis=0)))
    assert [w["ratio"] for w in summary["all"]["worst"]] == pytest.approx(ratios.max(axis=0).tolist())


def test_a_shifted_movement_is_harder_for_the_baseline_than_an_in_library_one(small_report):
    groups = small_report["groups"]["paper_1d"]
    for f in range(len(FRACTIONS)):
        shifted, in_library = (groups[name]["baseline"]["mean_distance"][f] for name in ("shift_+1", "in_library"))
        assert shifted > 5 * in_library


# ------------------------------------------------------------------ fit convergence
def test_eq8_fit_of_scaled_and_shifted_copies_is_within_10_percent_by_half_observed(tune_libraries):
    """Issue 13's target with config/adaptive.yaml: the paper library's first primitive's mean scaled by 0.5 ... 2 and
    shifted by -1 ... +1 ranges; u_n within 10 % of s and v_n within 10 % of a range of b at 50 % observed,
    while at the first sample the prior (1, 0) still decides."""
    library = tune_libraries["paper_1d"]
    convergence = synthetic.fit_convergence(library, params=load_params_file(ROOT / "config" / "adaptive.yaml"))
    half = observed_index(N_SAMPLES, 0.5)
    assert [(c["scale"], c["shift_of_range"]) for c in convergence["cases"]] == list(CONVERGENCE_TRANSFORMS)
    for case in convergence["cases"]:
        scale, shift = case["scale"], case["shift_of_range"]
        assert case["u"].shape == case["v_of_range"].shape == (N_SAMPLES, 1)
        assert abs(case["u"][half, 0] - scale) <= 0.1 * scale, (scale, shift, case["u"][half, 0])
        assert abs(case["v_of_range"][half, 0] - shift) <= 0.1, (scale, shift, case["v_of_range"][half, 0])
        assert abs(case["u"][0, 0] - 1.0) < abs(scale - 1.0) / 2 or scale == 1.0


def test_fit_convergence_feeds_the_movement_its_name_says(tune_libraries):
    """The constructed movement is s E[X_n] + b range: its clean fit (no prior, all of it seen) is (s, b range)."""
    library = tune_libraries["bumps_3d"]
    convergence = synthetic.fit_convergence(library, primitive=1, transforms=((1.5, -0.5),),
                                            params=dict(fit_prior_weight=0.0, scale_penalty=1e-6,
                                                        continuity_weight=10.0))
    case = convergence["cases"][0]
    np.testing.assert_allclose(case["u"][-1], 1.5, rtol=0.05)
    np.testing.assert_allclose(case["v_of_range"][-1], -0.5, atol=0.05)


# ------------------------------------------------------------------------- command
@pytest.fixture
def synthetic_cli():
    return cli.main


def test_command_writes_the_report_as_json(synthetic_cli, tmp_path, capsys):
    params = tmp_path / "params.yaml"
    params.write_text("observation_noise: 0.05\n")
    target, figure = tmp_path / "synthetic.json", tmp_path / "fit.png"
    assert synthetic_cli(["benchmark", "synthetic", "--split", "tune", "--cases", "1", "--libraries", "paper_1d",
                          "--params", str(params), "--json", str(target), "--fit-figure", str(figure)]) == 0
    out = capsys.readouterr().out
    assert "benchmark synthetic, split tune" in out and "paper_1d   scale_2" in out and f"wrote {target}" in out
    assert f"wrote {figure}" in out and figure.read_bytes().startswith(b"\x89PNG")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit.png", "params.yaml", "synthetic.json"]   # no temporary

    report = json.loads(target.read_text())
    assert report["split"] == "tune" and report["cases_per_group"] == 1 and report["fractions"] == list(FRACTIONS)
    assert set(report) == {"split", "cases_per_group", "n_samples", "fractions", "ratio_limit", "parameters",
                           "libraries", "transforms", "cases", "groups", "summary"}
    assert [report["parameters"][method]["observation_noise"] for method in METHODS] == [0.05, 0.05]
    assert list(report["libraries"]) == ["paper_1d"] and report["libraries"]["paper_1d"]["n_dofs"] == 1
    assert list(report["transforms"]) == [t.name for t in TRANSFORMS]
    assert list(report["groups"]["paper_1d"]) == [t.name for t in TRANSFORMS]
    assert len(report["cases"]) == len(TRANSFORMS)
    for record in report["cases"]:
        transform = TRANSFORM[record["transform"]]
        assert set(record["errors"]) == set(METHODS)
        for method in METHODS:
            assert set(record["errors"][method]) == set(SCORES)
            assert all(len(values) == len(FRACTIONS) for values in record["errors"][method].values())
        assert len(record["ratio"]) == len(FRACTIONS)
        assert ("fit" in record) == transform.is_scaled_copy
        assert ("fit" in report["groups"]["paper_1d"][transform.name]) == transform.is_scaled_copy
        if "fit" in record:
            assert np.shape(record["fit"]["scale"]) == np.shape(record["fit"]["shift"]) == (len(FRACTIONS), 1)
            assert len(record["fit"]["true_scale"]) == 1
    for scope in ("paper_1d", "all"):
        summary = report["summary"][scope]
        assert len(summary["worst"]) == len(summary["cases_over_limit"]) == len(FRACTIONS)
        assert len(summary["novel_geometric_mean_ratio"]) == len(FRACTIONS)


@pytest.mark.parametrize("argv, message", [
    (["--cases", "0"], "--cases must be in [1, 999], got 0"),
    (["--cases", "1000"], "--cases must be in [1, 999], got 1000"),
    (["--cases", "two"], "argument --cases: invalid int value: 'two'"),
    (["--libraries", "paper_1d,nope"],
     "--libraries: unknown library 'nope' (libraries: paper_1d, bumps_3d, varied_3d)"),
    (["--libraries", ","], "--libraries: give at least one library"),
    (["--split", "test"], "argument --split: invalid choice: 'test'"),
    (["--json", "/no/such/folder/report.json"], "--json: folder /no/such/folder does not exist"),
    (["--fit-figure", "/no/such/folder/fit.png"], "--fit-figure: folder /no/such/folder does not exist"),
    (["--params", "/no/such/params.yaml"], "--params: cannot read /no/such/params.yaml"),
])
def test_bad_arguments_exit_2_with_one_line(synthetic_cli, capsys, argv, message):
    assert synthetic_cli(["benchmark", "synthetic", "--cases", "1", "--libraries", "paper_1d", *argv]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert err.startswith("promp-predictor: error:") and message in err and "\n" not in err
    assert captured.out == ""


def test_run_benchmark_rejects_a_bad_split_and_no_library():
    with pytest.raises(ValueError, match="split must be one of tune, held-out"):
        run_benchmark("test", progress=False)
    with pytest.raises(ValueError, match="give at least one library"):
        run_benchmark(Split.TUNE, libraries=(), progress=False)
    with pytest.raises(ValueError, match="unknown library 'nope'"):
        run_benchmark(Split.TUNE, libraries=("nope",), progress=False)
