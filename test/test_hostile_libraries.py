"""Hostile library files (issue 11): the loader and the CLI refuse each one with one line naming file and field.

The corpus is written at test time by ``hostile_libraries.build_corpus``. The loader must refuse
every file with a LibraryFormatError, within REFUSAL_SECONDS and without allocating
REFUSAL_BYTES (measured with tracemalloc, which sees numpy's and Python's allocations); the CLI
must exit 2 with one line on stderr and no traceback.
"""

import subprocess
import sys
import time
import tracemalloc

import numpy as np
import pytest
import yaml
from hostile_libraries import base_library, build_corpus

from promp_predictor_ros.cli import main
from promp_predictor_ros.core import LibraryFormatError, ProMPLibrary, library

REFUSAL_SECONDS = 5.0
REFUSAL_BYTES = 500 * 2**20
#: The hostile files with which issue 11 crashed the old loader (a traceback, a MemoryError, a hang).
CRASHED_THE_OLD_LOADER = ("npz_n_basis_1e9", "npz_declared_covariances_7_tib", "npy_named_npz",
                          "yaml_alias_bomb_in_mean", "yaml_nested_100000_deep", "yaml_inhomogeneous_dof_names",
                          "npz_zip_bomb")
#: The ones it accepted although they are wrong.
FOOLED_THE_OLD_LOADER = ("npz_complex_covariances", "npz_n_basis_25_7", "npz_datetime_durations", "npz_n_demos_0",
                         "npz_n_demos_-3", "npz_duration_1e-300", "npz_duration_1e300", "npz_means_1e300",
                         "npz_covariances_1e300")


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    return build_corpus(tmp_path_factory.mktemp("hostile"))


@pytest.fixture
def trajectories(tmp_path):
    path = tmp_path / "trajectories.npz"
    phase = np.linspace(0.0, 1.0, 40)
    np.savez(path, a=np.c_[phase, phase ** 2])
    return path


def _refusal(path) -> str:
    with pytest.raises(LibraryFormatError) as refused:
        ProMPLibrary.load(path)
    return str(refused.value)


def test_the_corpus_covers_the_classes_of_the_issue_and_its_base_is_valid(corpus, tmp_path):
    assert set(CRASHED_THE_OLD_LOADER + FOOLED_THE_OLD_LOADER) <= {case.name for case in corpus}
    base = base_library()
    for suffix in (".npz", ".yaml"):
        base.save(tmp_path / f"base{suffix}")
        assert ProMPLibrary.load(tmp_path / f"base{suffix}").names == ("reach", "wave")


def test_every_hostile_file_is_refused_naming_file_and_field_fast_and_small(corpus):
    problems = {}
    for case in corpus:
        start = time.perf_counter()
        message = _refusal(case.path)
        seconds = time.perf_counter() - start
        tracemalloc.start()
        try:
            _refusal(case.path)
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        if not (message.startswith(f"{case.path}: ") and case.expected in message and "\n" not in message):
            problems[case.name] = message
        if seconds > REFUSAL_SECONDS or peak > REFUSAL_BYTES:
            problems[case.name] = f"{seconds:.2f} s, {peak / 2**20:.0f} MiB"
    assert problems == {}


def test_the_zip_bomb_is_refused_without_decompressing_it(corpus):
    bomb = next(case for case in corpus if case.name == "npz_zip_bomb")
    assert bomb.path.stat().st_size < 1 * 2**20
    tracemalloc.start()
    try:
        assert "bytes uncompressed" in _refusal(bomb.path)
        assert tracemalloc.get_traced_memory()[1] < 4 * 2**20
    finally:
        tracemalloc.stop()


def test_the_cli_refuses_every_hostile_library_with_exit_2_and_one_line(corpus, trajectories, tmp_path, capsys):
    for case in corpus:
        code = main(["evaluate", str(trajectories), "--library", str(case.path), "--method", "library",
                     "--json", str(tmp_path / "out.json")])
        err = capsys.readouterr().err
        assert code == 2, case.name
        assert err.count("\n") == 1 and err.startswith(f"promp-predictor: error: {case.path}: "), (case.name, err)
        assert case.expected in err, (case.name, err)
    assert not (tmp_path / "out.json").exists()


def test_the_console_command_exits_2_on_hostile_libraries_without_traceback(corpus, trajectories, tmp_path):
    """A process per file that crashed the old loader, so a crash, a MemoryError or a hang of the real
    command would show (every file goes through the CLI in-process above)."""
    commands = {case.name: [sys.executable, "-m", "promp_predictor_ros.cli", "evaluate", str(trajectories),
                            "--library", str(case.path), "--method", "baseline",
                            "--json", str(tmp_path / f"{case.name}.json")]
                for case in corpus if case.name in CRASHED_THE_OLD_LOADER}
    names = list(commands)
    for batch in range(0, len(names), 4):
        running = {name: subprocess.Popen(commands[name], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                   for name in names[batch:batch + 4]}
        for name, process in running.items():
            out, err = process.communicate(timeout=120)
            assert process.returncode == 2, (name, err)
            assert len(err.splitlines()) == 1 and "Traceback" not in err and out == "", (name, err)
            assert err.startswith("promp-predictor: error: ") and name in err


def _one_primitive(n_basis: int, duration: float, n_demos: int) -> ProMPLibrary:
    phase = np.linspace(0.0, 1.0, 2 * n_basis)
    trained = ProMPLibrary.train({"line": [phase, phase ** 2]}, n_basis=n_basis)
    trained.primitives[0].duration, trained.primitives[0].n_demos = duration, n_demos
    return trained


@pytest.mark.parametrize("suffix", [".npz", ".yaml"])
def test_libraries_at_the_bounds_load_and_one_step_beyond_is_refused(tmp_path, suffix):
    edge = _one_primitive(library.MAX_N_BASIS if suffix == ".npz" else 40, library.MIN_DURATION, 1)
    edge.save(tmp_path / f"edge{suffix}")
    loaded = ProMPLibrary.load(tmp_path / f"edge{suffix}")
    assert loaded.basis == edge.basis and loaded.primitives[0].duration == library.MIN_DURATION
    _one_primitive(5, library.MAX_DURATION, library.MAX_DEMOS).save(tmp_path / f"long{suffix}")
    assert ProMPLibrary.load(tmp_path / f"long{suffix}").primitives[0].n_demos == library.MAX_DEMOS
    for i, (beyond, field) in enumerate(((_one_primitive(5, library.MIN_DURATION * 0.99, 1), "durations"),
                                         (_one_primitive(5, library.MAX_DURATION * 1.01, 1), "durations"),
                                         (_one_primitive(5, 1.0, library.MAX_DEMOS + 1), "n_demos"))):
        path = tmp_path / f"beyond{i}{suffix}"
        with pytest.raises(LibraryFormatError, match=rf"beyond{i}\{suffix}: not written, .*field '{field}'"):
            beyond.save(path)
        assert not path.exists()
        content = beyond.to_dict()
        if suffix == ".npz":
            np.savez(path, **{key: np.asarray(value) for key, value in content.items()})
            assert f"field '{field}'" in _refusal(path)


@pytest.mark.parametrize("suffix", [".npz", ".yaml"])
def test_damaged_copies_of_a_library_load_or_are_refused_in_one_line(tmp_path, suffix):
    """Seeded random byte damage: nothing but a LibraryFormatError ever leaves the loader."""
    original = tmp_path / f"library{suffix}"
    base_library().save(original)
    data = original.read_bytes()
    rng = np.random.default_rng(11)
    damaged = tmp_path / f"damaged{suffix}"
    outcomes = {"loaded": 0, "refused": 0}
    for _ in range(300):
        copy = bytearray(data)
        for _ in range(rng.choice([1, 2, 5, 20])):
            at = int(rng.integers(len(copy)))
            kind = rng.random()
            if kind < 0.6:
                copy[at] = int(rng.integers(256))
            elif kind < 0.8:
                del copy[at:at + int(rng.integers(1, 50))]
            else:
                copy[at:at] = rng.bytes(int(rng.integers(1, 10)))
        damaged.write_bytes(bytes(copy))
        try:
            ProMPLibrary.load(damaged)
            outcomes["loaded"] += 1
        except LibraryFormatError as error:
            assert str(error).startswith(f"{damaged}: ") and "\n" not in str(error)
            outcomes["refused"] += 1
    assert outcomes["refused"] > 200


def _statistics_cases():
    """Hostile values of the version 3 statistics: ``(name, field changed, its new value, expected field)``."""
    arrays = {key: np.asarray(value) for key, value in base_library().to_dict().items()}
    scatters, size = arrays["weight_scatters"], arrays["weight_scatters"].shape[-1]
    asymmetric = scatters.copy()
    asymmetric[0, 0, 1] += 1.0
    indefinite = scatters.copy()
    indefinite[1] -= 10.0 * np.abs(scatters[1]).max() * np.eye(size)
    nan = scatters.copy()
    nan[0, 2, 2] = np.nan
    return [("timed_beyond_n_demos", "timed_demos", np.array([5, 3]), "field 'timed_demos'"),
            ("timed_negative", "timed_demos", np.array([4, -1]), "field 'timed_demos'"),
            ("timed_2_5", "timed_demos", np.array([2.5, 3.0]), "field 'timed_demos'"),
            ("timed_text", "timed_demos", np.array(["4", "3"]), "field 'timed_demos'"),
            ("scatter_nan", "weight_scatters", nan, "field 'weight_scatters'"),
            ("scatter_1e300", "weight_scatters", scatters + 1e300 * np.eye(size), "field 'weight_scatters'"),
            ("scatter_asymmetric", "weight_scatters", asymmetric, "field 'weight_scatters[0]' (reach): not symmetric"),
            ("scatter_indefinite", "weight_scatters", indefinite,
             "field 'weight_scatters[1]' (wave): not positive semi-definite"),
            ("scatter_wrong_shape", "weight_scatters", scatters[:, :5, :5], "field 'weight_scatters'"),
            ("scatter_complex", "weight_scatters", scatters.astype(np.complex128), "field 'weight_scatters'"),
            ("scatter_pickled", "weight_scatters", scatters.astype(object), "field 'weight_scatters'")]


@pytest.mark.parametrize("name, field, value, expected", _statistics_cases(), ids=[c[0] for c in _statistics_cases()])
def test_hostile_demonstration_statistics_are_refused_naming_the_field(tmp_path, name, field, value, expected):
    """The version 3 fields go through the same checks: declared shape and dtype before the data, then
    the value bounds, in both formats, and ``save`` refuses to write them."""
    arrays = {key: np.asarray(v) for key, v in base_library().to_dict().items()}
    arrays[field] = value
    path = tmp_path / f"{name}.npz"
    np.savez(path, **arrays)
    message = _refusal(path)
    assert message.startswith(f"{path}: ") and expected in message and "\n" not in message
    if value.dtype.kind not in "iuf" or value.shape != base_library().to_dict()[field].shape:
        return                                      # a dtype or shape only an .npz can declare
    yaml_path = tmp_path / f"{name}.yaml"
    base_library().save(yaml_path)
    document = yaml.safe_load(yaml_path.read_text())
    key = {"timed_demos": "timed_demos", "weight_scatters": "weight_scatter"}[field]
    for entry, item in zip(document["primitives"], value):
        entry[key] = item.tolist()
    yaml_path.write_text(yaml.safe_dump(document))
    message = _refusal(yaml_path)
    assert message.startswith(f"{yaml_path}: ") and expected.split(" (")[0].split("[")[0] in message
