"""The reconstruction of the paper's Sec. IV and the ``experiments`` subcommand."""

import json
import struct

import numpy as np
import pytest

from promp_predictor_ros.cli import main
from promp_predictor_ros.core import METHODS, PARAMETERS, make_predictor
from promp_predictor_ros.core.parameters import method_parameters
from promp_predictor_ros.experiments import (
    FIGURE_2_FRACTIONS,
    FIGURE_2_TRAJECTORIES,
    FIGURE_3_FRACTIONS,
    FIGURE_3_TRAJECTORIES,
    FIGURE_4_FRACTIONS,
    FIGURE_4_TRAJECTORIES,
    N_SAMPLES,
    PRIMITIVE_SHAPES,
    TR2_SHIFT,
    TR3_SCALE,
    TR5_SHIFT,
    TR6_COEFFICIENTS,
    novelty_table,
    paper_setup,
    run_trajectory,
)

PHASE = np.linspace(0.0, 1.0, N_SAMPLES)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def setup():
    return paper_setup(seed=0)


def test_paper_setup_is_deterministic_per_seed(setup):
    library, trajectories = setup
    again_library, again = paper_setup(seed=0)
    other_library, other = paper_setup(seed=1)
    assert list(trajectories) == [f"Tr{i}" for i in range(1, 9)]
    for key in trajectories:
        np.testing.assert_array_equal(trajectories[key], again[key])
    np.testing.assert_array_equal(library.stacked_means(), again_library.stacked_means())
    np.testing.assert_array_equal(library.stacked_covariances(), again_library.stacked_covariances())
    assert not np.allclose(trajectories["Tr1"], other["Tr1"])
    assert not np.allclose(library.stacked_means(), other_library.stacked_means())


def test_library_has_two_one_dimensional_primitives(setup):
    library, trajectories = setup
    assert library.names == tuple(PRIMITIVE_SHAPES)
    assert library.n_dofs == 1
    assert all(values.shape == (N_SAMPLES,) and np.all(np.isfinite(values)) for values in trajectories.values())
    # The two primitives peak where their bells were drawn.
    for name, shape in PRIMITIVE_SHAPES.items():
        mean, _ = library[name].trajectory(library.basis, PHASE)
        assert abs(PHASE[np.argmax(mean[:, 0])] - shape["center"][0]) < 0.03


def test_transformed_trajectories_are_the_transformations_they_claim(setup):
    library, tr = setup
    np.testing.assert_allclose(tr["Tr2"] - tr["Tr1"], TR2_SHIFT)
    np.testing.assert_allclose(tr["Tr3"] / tr["Tr1"], TR3_SCALE)
    np.testing.assert_allclose(tr["Tr5"] - tr["Tr4"], TR5_SHIFT)
    means = [library[name].trajectory(library.basis, PHASE)[0][:, 0] for name in library.names]
    np.testing.assert_allclose(tr["Tr6"], TR6_COEFFICIENTS[0] * means[0] + TR6_COEFFICIENTS[1] * means[1])


def test_asymmetric_trajectory_falls_slower_than_it_rises(setup):
    tr4 = setup[1]["Tr4"]
    peak = int(np.argmax(tr4))
    half = tr4.min() + 0.5 * (tr4.max() - tr4.min())
    left_width = peak - np.flatnonzero(tr4[:peak] < half)[-1]
    right_width = np.flatnonzero(tr4[peak:] < half)[0]
    assert right_width > 2 * left_width


def test_inverted_right_side_mirrors_the_bell_about_its_peak(setup):
    tr7 = setup[1]["Tr7"]
    shape = {key: mean for key, (mean, _) in PRIMITIVE_SHAPES["primitive_1"].items()}
    peak_value = shape["base"] + shape["amplitude"]
    left = PHASE < shape["center"]
    assert np.all(np.diff(tr7) >= 0)                     # rises on both sides of the peak
    # Right of the peak it is the bell reflected: peak + (peak - bell).
    mirrored = np.interp(2 * shape["center"] - PHASE[~left], PHASE, tr7)
    np.testing.assert_allclose(tr7[~left] - peak_value, peak_value - mirrored, atol=0.05)


def test_periodic_trajectory_repeats_every_half_movement(setup):
    tr8 = setup[1]["Tr8"]
    shifted = np.interp(PHASE[:50] + 0.5, PHASE, tr8)
    np.testing.assert_allclose(tr8[:50], shifted, atol=0.05)


def test_novelty_orders_the_trajectories_as_the_paper(setup):
    library, trajectories = setup
    table = novelty_table(library, trajectories, observation_noise=0.01)["primitive_1"]
    n_d = {key: row["n_d"][0] for key, row in table.items()}
    assert n_d["Tr1"] < 0.2                                # in-library
    assert abs(n_d["Tr2"] - TR2_SHIFT) < 0.2               # a shift of 2 is 2 away
    assert n_d["Tr1"] == min(n_d.values())
    assert all(table[key]["n_m"][0] > 5 * table["Tr1"]["n_m"][0] for key in ("Tr2", "Tr4", "Tr5", "Tr8"))


def test_method_parameters_gives_each_method_its_own():
    split = method_parameters({"forgetting_factor": 0.9, "observation_noise": 0.02})
    assert split == {"library": {"forgetting_factor": 0.9, "observation_noise": 0.02},
                     "baseline": {"observation_noise": 0.02}}
    with pytest.raises(ValueError, match="unknown parameter.*no_such"):
        method_parameters({"no_such": 1})


def test_run_trajectory_scores_every_prediction_and_keeps_target_weights(setup):
    library, trajectories = setup
    predictor = make_predictor("library", library)
    run = run_trajectory(predictor, trajectories["Tr2"], keep_target_weights=[10, 50])
    assert len(run.predictions) == N_SAMPLES
    assert run.mean_distance.shape == run.mahalanobis.shape == (N_SAMPLES - 1,)
    assert np.all(np.isfinite(run.mean_distance)) and np.all(run.mahalanobis >= 0)
    assert set(run.target_weights) == {10, 50}
    assert run.target_weights[50].shape == (1, library.basis.n_basis)
    # The target weights track the trajectory observed just before t_k (at the defaults 0.08 and 0.21 at the
    # centers before, 0.55 at the one just reached, whose basis function the samples have covered half of).
    centers = library.basis.centers
    near = (centers <= PHASE[50]) & (centers > PHASE[50] - 0.1)
    values = np.interp(centers[near], PHASE, trajectories["Tr2"])
    assert np.max(np.abs(run.target_weights[50][0, near] - values)) < 0.6


@pytest.fixture(scope="module")
def experiments_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("experiments")
    params = out / "params.yaml"
    params.write_text("observation_noise: 0.02\nforgetting_factor: 0.9\n")
    status = main(["experiments", "--out", str(out / "result"), "--seed", "3", "--params", str(params)])
    return status, out / "result"


def test_experiments_writes_figures_and_tables(experiments_run):
    status, out = experiments_run
    assert status == 0
    # One column per observed fraction plus the error column (Fig. 3: plus coefficients and contributions),
    # one row per trajectory: 3 x 2.4 inches a panel (2.8 in Fig. 4) and 0.8 for the legend, at 100 dpi.
    expected = {"figure2.png": (len(FIGURE_2_FRACTIONS) + 1, len(FIGURE_2_TRAJECTORIES), 240),
                "figure3.png": (len(FIGURE_3_FRACTIONS) + 3, len(FIGURE_3_TRAJECTORIES), 240),
                "figure4.png": (len(FIGURE_4_FRACTIONS) + 1, len(FIGURE_4_TRAJECTORIES), 280)}
    for name, (columns, rows, row_height) in expected.items():
        data = (out / name).read_bytes()
        assert data[:8] == PNG_SIGNATURE
        width, height = struct.unpack(">II", data[16:24])             # the IHDR chunk
        assert (width, height) == (300 * columns, row_height * rows + 80), name
    assert (out / "calibration.png").read_bytes()[:8] == PNG_SIGNATURE
    markdown = (out / "table1.md").read_text()
    assert markdown.count("| primitive_") == 4              # two primitives x (n_d, n_m)
    table = json.loads((out / "table1.json").read_text())
    assert table["observation_noise"] == 0.02
    assert set(table["novelty"]) == set(PRIMITIVE_SHAPES)
    assert all(len(row) == 8 for row in table["novelty"].values())


def test_experiments_errors_json_holds_both_methods_with_the_given_parameters(experiments_run, capsys):
    _, out = experiments_run
    report = json.loads((out / "errors.json").read_text())
    assert report["seed"] == 3 and report["fractions"] == [0.25, 0.5, 0.75]
    assert set(report["errors"]) == set(METHODS)
    for method in METHODS:
        assert list(report["errors"][method]) == [f"Tr{i}" for i in range(1, 9)]
        for scores in report["errors"][method].values():
            assert len(scores["mean_distance"]) == len(scores["mahalanobis"]) == 3
            assert np.all(np.isfinite(scores["mean_distance"] + scores["mahalanobis"]))
    assert report["parameters"]["library"]["forgetting_factor"] == 0.9
    assert report["parameters"]["baseline"]["observation_noise"] == 0.02
    assert report["parameters"]["library"]["calibration"] is True          # the tools' default
    for method in METHODS:
        assert set(report["groups"]) == {"in library", "novel"}
        novel, raw = report["groups"]["novel"][method], report["groups"]["novel"][method]["raw"]
        assert novel["mean_distance"] == pytest.approx(np.mean([report["errors"][method][f"Tr{i}"]["mean_distance"]
                                                                for i in range(2, 9)], axis=0).tolist())
        coverages = novel["coverage"]["2"] + novel["worst_coverage"]["2"] + raw["coverage"]["2"]
        assert all(0.0 <= c <= 1.0 for c in coverages)
    defaults = {spec.name: spec.default for spec in PARAMETERS["library"]}
    assert report["parameters"]["library"]["approach_decay"] == defaults["approach_decay"]


def test_experiments_errors_match_the_evaluate_path(experiments_run):
    """errors.json is what `evaluate` would report for the same trajectory and parameters."""
    from promp_predictor_ros.core.evaluation import evaluate_trajectory

    _, out = experiments_run
    report = json.loads((out / "errors.json").read_text())
    library, trajectories = paper_setup(seed=3)
    predictor = make_predictor("baseline", library, observation_noise=0.02, calibration=True)
    scores = evaluate_trajectory(predictor, trajectories["Tr4"], report["fractions"])
    reported = report["errors"]["baseline"]["Tr4"]
    np.testing.assert_allclose(reported["mean_distance"], scores["mean_distance"])
    np.testing.assert_allclose(reported["mahalanobis"], scores["mahalanobis"])
    np.testing.assert_allclose(reported["crps"], scores["crps"])
    np.testing.assert_allclose(reported["raw"]["coverage"]["2"], scores["raw"]["coverage"]["2"])


@pytest.mark.parametrize("content, message", [
    ("no_such_parameter: 1\n", "unknown parameter(s) no_such_parameter"),
    ("forgetting_factor: 7\n", "forgetting_factor"),
])
def test_experiments_bad_params_exit_2_with_one_line(tmp_path, capsys, content, message):
    params = tmp_path / "params.yaml"
    params.write_text(content)
    assert main(["experiments", "--out", str(tmp_path / "out"), "--params", str(params)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("promp-predictor: error:") and message in err and "\n" not in err


def test_experiments_negative_seed_exits_2_with_one_line(tmp_path, capsys):
    assert main(["experiments", "--out", str(tmp_path / "out"), "--seed", "-1"]) == 2
    assert capsys.readouterr().err.strip() == "promp-predictor: error: --seed must be >= 0, got -1"
    assert not (tmp_path / "out").exists()
