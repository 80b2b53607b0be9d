"""The promp-predictor CLI: train and evaluate, and every error path by exit code and message."""

import ast
import json
import os
import stat
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from promp_predictor_ros.cli import main
from promp_predictor_ros.cli_support import write_text_atomically
from promp_predictor_ros.core import ProMPLibrary
from promp_predictor_ros.core.library import write_atomically

PHASE = np.linspace(0, 1, 50)


@pytest.fixture
def demos_npz(tmp_path):
    rng = np.random.default_rng(0)
    arrays = {f"up/{i}": np.stack([PHASE + rng.normal(0, .02), PHASE ** 2], 1) for i in range(4)}
    arrays.update({f"down/{i}": np.stack([1 - PHASE + rng.normal(0, .02), np.sin(PHASE)], 1) for i in range(3)})
    path = tmp_path / "demos.npz"
    np.savez(path, **arrays)
    return path


@pytest.fixture
def library_path(tmp_path, demos_npz):
    path = tmp_path / "lib.yaml"
    assert main(["train", str(demos_npz), "--out", str(path), "--n-basis", "8"]) == 0
    return path


def run_cli(args, capsys):
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_train_from_npz_writes_a_library(library_path, capsys):
    library = ProMPLibrary.load(library_path)
    assert library.names == ("up", "down") and library.n_dofs == 2 and library.basis.n_basis == 8
    assert library["up"].n_demos == 4 and library["down"].n_demos == 3


def test_train_and_evaluate_create_the_folder_they_write_to(tmp_path, demos_npz, capsys):
    assert main(["train", str(demos_npz), "--out", str(tmp_path / "new" / "lib.npz")]) == 0
    np.savez(tmp_path / "test.npz", a=np.stack([PHASE, PHASE ** 2], 1))
    assert main(["evaluate", str(tmp_path / "test.npz"), "--library", str(tmp_path / "new" / "lib.npz"),
                 "--method", "baseline", "--json", str(tmp_path / "other" / "errors.json")]) == 0
    assert json.loads((tmp_path / "other" / "errors.json").read_text())["method"] == "baseline"


def test_train_from_csv_folder_with_time_column(tmp_path, capsys):
    for primitive, duration in (("reach", 2.0), ("retract", 1.0)):
        (tmp_path / "demos" / primitive).mkdir(parents=True)
        for i in range(3):
            t = np.linspace(0, duration * (1 + 0.1 * i), 40)
            rows = "\n".join(f"{a},{np.sin(a)},{np.cos(a)}" for a in t)
            (tmp_path / "demos" / primitive / f"{i}.csv").write_text("t,shoulder,elbow\n" + rows + "\n")
    code, out, err = run_cli(["train", tmp_path / "demos", "--out", tmp_path / "lib.npz"], capsys)
    assert code == 0, err
    library = ProMPLibrary.load(tmp_path / "lib.npz")
    assert library.dof_names == ("shoulder", "elbow")
    assert library["reach"].duration == pytest.approx(2.2) and library["retract"].duration == pytest.approx(1.1)
    assert "2 primitives x 2 DoFs" in out


def test_evaluate_writes_json_and_table(tmp_path, library_path, capsys):
    np.savez(tmp_path / "test.npz", near=np.stack([PHASE, PHASE ** 2], 1), far=np.stack([PHASE + 1, PHASE], 1))
    for method in ("library", "baseline"):
        out_json = tmp_path / f"{method}.json"
        code, out, err = run_cli(["evaluate", "--library", library_path, tmp_path / "test.npz", "--method", method,
                                  "--fractions", "0.3,0.6", "--json", out_json], capsys)
        assert code == 0, err
        report = json.loads(out_json.read_text())
        assert report["method"] == method and report["fractions"] == [0.3, 0.6]
        assert report["calibration"] is True and report["parameters"]["calibration"] is True   # the tools' default
        assert set(report["trajectories"]) == {"near", "far"}
        for scores in report["trajectories"].values():
            assert len(scores["mean_distance"]) == len(scores["mahalanobis"]) == 2
            assert all(np.isfinite(scores["mean_distance"]))
            for variant in (scores, scores["raw"]):               # calibrated, then raw
                assert set(variant["coverage"]) == {"1", "2", "3"}
                assert all(0.0 <= c <= 1.0 for c in variant["coverage"]["2"])
                assert len(variant["coverage_per_dof"]["2"]) == 2 and all(c > 0 for c in variant["crps"])
                assert len(variant["reliability"]) == 2 and np.all(np.isfinite(variant["nll"]))
        assert "near" in out and "dist@0.3" in out
        assert "cov2@0.3" in out and "crps@0.6" in out and "calibrated" in out and " raw " in out

    # calibration off: the raw method as published, no raw duplicate
    (tmp_path / "off.yaml").write_text("calibration: false\n")
    code, out, err = run_cli(["evaluate", "--library", library_path, tmp_path / "test.npz", "--method", "library",
                              "--params", tmp_path / "off.yaml", "--json", tmp_path / "off.json"], capsys)
    assert code == 0, err
    report = json.loads((tmp_path / "off.json").read_text())
    assert report["calibration"] is False and "raw" not in report["trajectories"]["near"]
    assert "calibration off" in out and "calibrated" not in out


def test_evaluate_prints_the_table_without_json(tmp_path, library_path, capsys):
    np.savez(tmp_path / "test.npz", near=np.stack([PHASE, PHASE ** 2], 1))
    code, out, err = run_cli(["evaluate", tmp_path / "test.npz", "--library", library_path, "--method", "library"],
                             capsys)
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0] == "method: library, calibration on, timing true" and lines[1].split() == [
        "trajectory", "dist@0.25", "mahal@0.25", "dist@0.5", "mahal@0.5", "dist@0.75", "mahal@0.75"]
    assert lines[2].split()[0] == "near" and len(lines[2].split()) == 7 and lines[3].split()[0] == "mean"
    assert "wrote" not in out and sorted(p.name for p in tmp_path.iterdir()) == ["demos.npz", "lib.yaml", "test.npz"]


def test_evaluate_with_stamps_scores_in_time_true_and_live(tmp_path, library_path, capsys):
    """Stamps beside a trajectory: with --timing true the phase from its own duration (uniform stamps give
    the unstamped k/(T-1) evaluation), with live the duration estimated; a CSV with a t column is the same."""
    values = np.stack([PHASE, PHASE ** 2], 1)
    times = 1.3 * PHASE                                     # 1.3 s, the library's primitives last 1 s
    np.savez(tmp_path / "plain.npz", near=values)
    np.savez(tmp_path / "stamped.npz", near=values, **{"near/t": times})
    reports = {}
    for name, trajectories, timing in (("plain", "plain.npz", "true"), ("true", "stamped.npz", "true"),
                                       ("live", "stamped.npz", "live")):
        code, out, err = run_cli(["evaluate", tmp_path / trajectories, "--library", library_path, "--method",
                                  "library", "--timing", timing, "--json", tmp_path / f"{name}.json"], capsys)
        assert code == 0, err
        assert out.splitlines()[0] == f"method: library, calibration on, timing {timing}"
        assert "cov1@0.25" in out and "cov3@0.75" in out and "width@0.5" in out and "crps@0.5" in out
        assert ("dur@0.5" in out) == (timing == "live")
        reports[name] = json.loads((tmp_path / f"{name}.json").read_text())
    plain, true, live = (reports[k]["trajectories"]["near"] for k in ("plain", "true", "live"))
    np.testing.assert_allclose(true["mean_distance"], plain["mean_distance"], rtol=1e-9)
    np.testing.assert_allclose(true["raw"]["crps"], plain["raw"]["crps"], rtol=1e-9)
    assert true["duration"] == [pytest.approx(1.3)] * 3 and true["true_duration"] == pytest.approx(1.3)
    assert reports["live"]["timing"] == "live" and reports["live"]["stamped"] == ["near"]
    assert all(0.5 <= d <= 2.0 for d in live["duration"])          # within the speed range of 1 s primitives
    assert live["duration_std"][0] > 0 and live["mean_distance"] != true["mean_distance"]
    for variant in (live, live["raw"]):
        assert set(variant["coverage"]) == {"1", "2", "3"} and len(variant["half_width"]) == 3
        assert all(c > 0 for c in variant["crps"])

    rows = "\n".join(",".join(repr(float(v)) for v in row) for row in np.column_stack([times, values]))
    (tmp_path / "near.csv").write_text("t,x,y\n" + rows + "\n")
    code, out, err = run_cli(["evaluate", tmp_path / "near.csv", "--library", library_path, "--method", "library",
                              "--timing", "live", "--json", tmp_path / "csv.json"], capsys)
    assert code == 0, err
    from_csv = json.loads((tmp_path / "csv.json").read_text())["trajectories"]["near"]
    np.testing.assert_allclose(from_csv["mean_distance"], live["mean_distance"], rtol=1e-9)


@pytest.mark.parametrize("arrays, csv, message", [
    ({"a": "values"}, None, "--timing live needs time stamps: trajectory 'a' has none"),
    ({"a": "values", "a/t": "backwards"}, None, "time stamps 'a/t': must increase, but does not after sample 9"),
    ({"a": "values", "a/t": "short"}, None, "time stamps 'a/t': expected shape (50,), one stamp per sample, got (49,)"),
    ({"a": "values", "a/t": "column"}, None, "expected shape (50,), one stamp per sample, got (50, 1)"),
    ({"a": "values", "b/t": "stamps"}, None, "time stamps 'b/t' of no trajectory 'b'"),
    ({"a": "values", "a/t": "nan"}, None, "time stamps 'a/t': NaN or Inf at sample 3"),
    (None, "t,x,y\n0,0,0\n0.2,1,1\n0.1,2,2\n", "column t: must increase, but does not after sample 1"),
    (None, "x,y\n0,0\n1,1\n2,2\n", "--timing live needs time stamps: trajectory 'a' has none"),
])
def test_evaluate_live_bad_stamps_exit_2_with_one_line(tmp_path, library_path, capsys, arrays, csv, message):
    stamps = PHASE * 2.0
    choices = {"values": np.stack([PHASE, PHASE], 1), "stamps": stamps, "short": stamps[1:],
               "column": stamps[:, None], "backwards": np.concatenate([stamps[:10], stamps[9:-1]]),
               "nan": np.where(np.arange(50) == 3, np.nan, stamps)}
    if csv is None:
        path = tmp_path / "t.npz"
        np.savez(path, **{key: choices[value] for key, value in arrays.items()})
    else:
        path = tmp_path / "a.csv"
        path.write_text(csv)
    code, _, err = run_cli(["evaluate", path, "--library", library_path, "--method", "library", "--timing", "live"],
                           capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("promp-predictor: error: ")
    assert message in lines[0] and "Traceback" not in err


def subcommand_parsers() -> dict:
    """Every subcommand's parser, by name."""
    import argparse

    from promp_predictor_ros.cli import build_parser

    (commands,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(commands.choices)


def test_every_option_of_train_evaluate_and_replay_has_a_help_text():
    parsers = subcommand_parsers()
    missing = [f"{name} {action.option_strings[0] if action.option_strings else action.dest}"
               for name in ("train", "evaluate", "replay") for action in parsers[name]._actions if not action.help]
    assert missing == []


def test_train_and_evaluate_help_say_which_npz_keys_each_takes(capsys):
    parsers = subcommand_parsers()
    train, evaluate = parsers["train"].format_help(), parsers["evaluate"].format_help()
    assert "<primitive>/<demo>" in train and "unlike evaluate's flat keys" in train
    assert "flat keys" in evaluate and "unlike train's <primitive>/<demo> keys" in evaluate
    for option in ("--library", "--method", "--fractions"):
        assert option in evaluate
    assert "'library': the paper's library method" in evaluate and "in (0, 1)" in evaluate


def test_training_a_primitive_from_one_demonstration_warns(tmp_path, capsys):
    np.savez(tmp_path / "demos.npz", **{"once/0": np.stack([PHASE, PHASE ** 2], 1),
                                        "twice/0": np.stack([PHASE, PHASE], 1),
                                        "twice/1": np.stack([PHASE, -PHASE], 1)})
    code, out, err = run_cli(["train", tmp_path / "demos.npz", "--out", tmp_path / "lib.npz"], capsys)
    assert code == 0
    assert err.splitlines() == ["promp-predictor: warning: primitive 'once' has 1 demonstration: its covariance is "
                                "only the regularization, so its band does not say how the movement varies; train "
                                "it from several"]
    assert ProMPLibrary.load(tmp_path / "lib.npz")["once"].n_demos == 1


def test_evaluate_reads_the_nodes_params_file(tmp_path, library_path, capsys):
    np.savez(tmp_path / "test.npz", a=np.stack([PHASE, PHASE ** 2], 1))
    params = Path(__file__).resolve().parent.parent / "config" / "predictor.yaml"
    for method in ("library", "baseline"):
        code, _, err = run_cli(["evaluate", "--library", library_path, tmp_path / "test.npz", "--method", method,
                                "--params", params, "--json", tmp_path / "o.json"], capsys)
        assert code == 0, err
    # In a plain mapping every name must be a predictor parameter.
    (tmp_path / "p.yaml").write_text("horizon: 30\nstart_mode: motion\n")
    code, _, err = run_cli(["evaluate", "--library", library_path, tmp_path / "test.npz", "--method", "library",
                            "--params", tmp_path / "p.yaml", "--json", tmp_path / "o.json"], capsys)
    assert code == 2 and "unknown parameter(s) start_mode" in err


@pytest.mark.parametrize("setup, args, message", [
    (None, ["evaluate", "--library", "{lib}", "{tmp}/missing.npz", "--method", "library", "--json", "{tmp}/o.json"],
     "missing.npz: no such file"),
    (None, ["evaluate", "--library", "{tmp}/nolib.npz", "{tmp}/t.npz", "--method", "library", "--json", "{tmp}/o"],
     "nolib.npz: no such file"),
    ("corrupt", ["evaluate", "--library", "{tmp}/bad.npz", "{tmp}/t.npz", "--method", "library", "--json", "{tmp}/o"],
     "bad.npz: not a readable .npz file"),
    # Not a zip archive at all: numpy would take it for a pickle and say it "contains pickled data".
    ("garbage", ["evaluate", "--library", "{tmp}/garbage.npz", "{tmp}/t.npz", "--method", "library"],
     "garbage.npz: not a readable .npz file (not a zip archive of .npy arrays, as numpy.savez writes)"),
    ("garbage", ["evaluate", "--library", "{lib}", "{tmp}/garbage.npz", "--method", "library"],
     "garbage.npz: not a readable .npz file (not a zip archive"),
    ("garbage", ["train", "{tmp}/garbage.npz", "--out", "{tmp}/l.npz"],
     "garbage.npz: not a readable .npz file (not a zip archive"),
    ("nan", ["evaluate", "--library", "{lib}", "{tmp}/nan.npz", "--method", "library", "--json", "{tmp}/o"],
     "trajectory 'a': NaN or Inf at sample 7"),
    ("dofs", ["evaluate", "--library", "{lib}", "{tmp}/dofs.npz", "--method", "baseline", "--json", "{tmp}/o"],
     "trajectory 'a' has 3 DoFs, the library has 2"),
    (None, ["evaluate", "--library", "{lib}", "{tmp}/t.npz", "--method", "kalman", "--json", "{tmp}/o"],
     "argument --method: invalid choice: 'kalman'"),
    ("params", ["evaluate", "--library", "{lib}", "{tmp}/t.npz", "--method", "baseline", "--params", "{tmp}/p.yaml",
                "--json", "{tmp}/o"], "unknown parameter(s) no_such_parameter"),
    ("range", ["evaluate", "--library", "{lib}", "{tmp}/t.npz", "--method", "library", "--params", "{tmp}/r.yaml",
               "--json", "{tmp}/o"], "parameter 'forgetting_factor' must be in [0.5, 1], got 1.5"),
    (None, ["evaluate", "--library", "{lib}", "{tmp}/t.npz", "--method", "library", "--fractions", "0.5,1.2",
            "--json", "{tmp}/o"], "--fractions: every fraction must be in (0, 1)"),
    ("keys", ["train", "{tmp}/flat.npz", "--out", "{tmp}/l.npz"], "key 'demo1' is not of the form <primitive>/<demo>"),
    (None, ["train", "{tmp}/t.npz", "--out", "{tmp}/l.txt"], "key 'a' is not of the form"),
    ("demos", ["train", "{tmp}/demos.npz", "--out", "{tmp}/l.txt"], "unknown library format '.txt'"),
    (None, ["train", "--out", "{tmp}/l.npz"], "train: give either DEMOS or --bag BAG --topic TOPIC"),
    (None, ["frobnicate"], "invalid choice: 'frobnicate'"),
    # Refused before training: 10^5 basis functions asked numpy for a 75 GiB Gram matrix (a MemoryError traceback).
    ("demos", ["train", "{tmp}/demos.npz", "--out", "{tmp}/l.npz", "--n-basis", "100000"],
     "--n-basis must be from 2 to 1000"),
    ("wide", ["train", "{tmp}/wide.npz", "--out", "{tmp}/l.npz"],
     "--n-basis 25 x 200 DoFs is 5000 weights per primitive, a library file holds at most 4096: use --n-basis 20"),
    # A binary file as --params named neither the flag nor the file ('utf-8' codec can't decode ...).
    ("demos", ["evaluate", "--library", "{lib}", "{tmp}/t.npz", "--method", "library", "--params", "{tmp}/demos.npz"],
     "--params: {tmp}/demos.npz is not valid YAML"),
    (None, ["evaluate", "--library", "{lib}", "{tmp}/t.npz", "--method", "library", "--json", "/dev/full"],
     "/dev/full: No space left on device"),
])
def test_cli_errors_exit_2_with_one_line(tmp_path, library_path, capsys, setup, args, message):
    np.savez(tmp_path / "t.npz", a=np.stack([PHASE, PHASE], 1))
    if setup == "corrupt":
        (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 broken")
    elif setup == "garbage":
        (tmp_path / "garbage.npz").write_bytes(bytes(range(256)) * 4)
    elif setup == "nan":
        values = np.stack([PHASE, PHASE], 1)
        values[7, 1] = np.nan
        np.savez(tmp_path / "nan.npz", a=values)
    elif setup == "dofs":
        np.savez(tmp_path / "dofs.npz", a=np.stack([PHASE] * 3, 1))
    elif setup == "params":
        (tmp_path / "p.yaml").write_text("approach_decay: 2.0\nno_such_parameter: 1\n")
    elif setup == "range":
        (tmp_path / "r.yaml").write_text("forgetting_factor: 1.5\n")
    elif setup == "keys":
        np.savez(tmp_path / "flat.npz", demo1=PHASE)
    elif setup == "demos":
        np.savez(tmp_path / "demos.npz", **{"a/0": PHASE, "a/1": PHASE})
    elif setup == "wide":
        np.savez(tmp_path / "wide.npz", **{f"a/{i}": np.ones((10, 200)) for i in range(2)})
    filled = [a.format(tmp=tmp_path, lib=library_path) for a in args]
    message = message.format(tmp=tmp_path)
    code, out, err = run_cli(filled, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("promp-predictor: error: ")
    assert message in lines[0]
    assert "Traceback" not in err and "pickle" not in err


def test_console_script_exits_2_without_traceback(tmp_path):
    result = subprocess.run([sys.executable, "-m", "promp_predictor_ros.cli", "evaluate", "--library",
                             str(tmp_path / "x.npz"), str(tmp_path / "y.npz"), "--method", "library",
                             "--json", str(tmp_path / "o.json")], capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [f"promp-predictor: error: {tmp_path / 'x.npz'}: no such file"]


def test_commands_whose_dependencies_are_missing_exit_2_naming_them(monkeypatch, tmp_path, capsys):
    import importlib

    real_import = importlib.import_module

    def without_rosbags(name, package=None):
        if name in (".bagtools", ".replay_command"):
            raise ModuleNotFoundError("No module named 'rosbags'", name="rosbags")
        return real_import(name, package)

    monkeypatch.setattr(importlib, "import_module", without_rosbags)
    code, _, err = run_cli(["replay", "bags/arm_test", "--out", tmp_path / "o"], capsys)
    assert code == 2
    assert err.strip() == ("promp-predictor: error: replay: this command needs rosbags, which is not installed "
                           "here (pip install -r requirements.txt)")
    code, _, err = run_cli(["train", "--bag", "bags/arm_demos", "--out", tmp_path / "l.npz"], capsys)
    assert code == 2 and "this command needs rosbags" in err
    # The core's commands are unaffected.
    np.savez(tmp_path / "demos.npz", **{"a/0": PHASE, "a/1": PHASE ** 2})
    code, _, err = run_cli(["train", tmp_path / "demos.npz", "--out", tmp_path / "l.npz"], capsys)
    assert code == 0, err


def imported_modules(source: Path, root: Path) -> set:
    """Absolute names of the modules (and ``from`` targets) a source file of the package under ``root`` imports."""
    package = list(source.relative_to(root).parent.parts)
    names = set()
    for node in ast.walk(ast.parse(source.read_text(), str(source))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
    return names


def test_no_module_of_the_package_imports_the_cli():
    """cli.py only builds the parser and dispatches: what the commands share is in cli_support."""
    root = Path(__file__).resolve().parent.parent
    importers = [source.name for source in (root / "promp_predictor_ros").rglob("*.py")
                 if "promp_predictor_ros.cli" in imported_modules(source, root)]
    assert importers == []


def test_atomic_writes_replace_files_and_write_into_devices_and_pipes(tmp_path):
    """A device or pipe given as output is written into, never renamed over (as root, --json /dev/full replaced
    the device with a file); a failed write leaves the old file and no temporary file."""
    target = tmp_path / "out.json"
    target.write_text("old")
    target.chmod(0o640)
    write_text_atomically(target, "new")
    assert target.read_text() == "new" and (target.stat().st_mode & 0o777) == 0o640

    def failing(stream):
        stream.write(b"half")
        raise OSError(28, "No space left on device")
    with pytest.raises(OSError, match="No space left on device") as raised:
        write_atomically(target, failing)
    assert raised.value.filename == str(target)
    assert target.read_text() == "new" and sorted(tmp_path.iterdir()) == [target]

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with ThreadPoolExecutor(1) as pool:
        reader = pool.submit(fifo.read_text)
        write_text_atomically(fifo, "through the pipe")
        assert reader.result(timeout=10) == "through the pipe"
    assert stat.S_ISFIFO(fifo.stat().st_mode)
    with pytest.raises(OSError, match="No space left on device"):
        write_text_atomically("/dev/full", "x")
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)
