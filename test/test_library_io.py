"""Library files: exact npz <-> yaml round trip, clear errors for bad files, atomic writes."""

import builtins
import errno
import os
import stat

import numpy as np
import pytest
import yaml

from promp_predictor_ros.core import LibraryFormatError, ProMPLibrary
from promp_predictor_ros.core import library as library_module
from promp_predictor_ros.core.library import FORMAT_VERSION

PHASE = np.linspace(0, 1, 80)


@pytest.fixture
def library():
    rng = np.random.default_rng(7)
    demos = {"reach": [np.stack([np.sin(2 * PHASE) + rng.normal(0, .05), PHASE ** 2 * rng.uniform(.9, 1.1)], 1)
                       for _ in range(5)],
             "wave": [np.stack([np.cos(5 * PHASE) * rng.uniform(.9, 1.1), -PHASE + rng.normal(0, .05)], 1)
                      for _ in range(4)]}
    stamps = {"reach": [np.linspace(0, 2.0, 80)] * 5, "wave": [np.linspace(0, 1.5, 80)] * 4}
    return ProMPLibrary.train(demos, n_basis=9, timestamps=stamps, dof_names=["x", "y"])


def assert_same(a, b):
    assert a.names == b.names and a.dof_names == b.dof_names and a.basis == b.basis
    for p, q in zip(a.primitives, b.primitives):
        np.testing.assert_array_equal(p.mean, q.mean)
        np.testing.assert_array_equal(p.covariance, q.covariance)
        assert p.duration == q.duration and p.n_demos == q.n_demos


def test_npz_yaml_round_trip_is_exact(library, tmp_path):
    library.save(tmp_path / "lib.npz")
    from_npz = ProMPLibrary.load(tmp_path / "lib.npz")
    from_npz.save(tmp_path / "lib.yaml")
    from_yaml = ProMPLibrary.load(tmp_path / "lib.yaml")
    assert_same(library, from_npz)
    assert_same(library, from_yaml)
    from_yaml.save(tmp_path / "again.npz")
    assert_same(library, ProMPLibrary.load(tmp_path / "again.npz"))
    assert library["reach"].duration == pytest.approx(2.0) and library.duration == pytest.approx(1.75)


def test_yaml_is_human_readable(library, tmp_path):
    library.save(tmp_path / "lib.yaml")
    document = yaml.safe_load((tmp_path / "lib.yaml").read_text())
    assert document["format_version"] == FORMAT_VERSION and document["basis"]["n_basis"] == 9
    assert [p["name"] for p in document["primitives"]] == ["reach", "wave"]
    assert len(document["primitives"][0]["mean"]) == 2 and len(document["primitives"][0]["mean"][0]) == 9


def _edit_yaml(library, tmp_path, edit):
    path = tmp_path / "lib.yaml"
    library.save(path)
    document = yaml.safe_load(path.read_text())
    edit(document)
    path.write_text(yaml.safe_dump(document))
    return path


def _edit_npz(library, tmp_path, **changes):
    content = {k: np.asarray(v) for k, v in library.to_dict().items()}
    content.update(changes)
    path = tmp_path / "lib.npz"
    np.savez(path, **content)
    return path


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["primitives"][1].__setitem__("covariance", (-np.eye(18)).tolist()),
     "field 'covariances[1]' (wave): not positive definite"),
    (lambda d: d["primitives"][0]["mean"][0].__setitem__(3, float("nan")), "field 'means': contains NaN or Inf"),
    (lambda d: d["primitives"][1].__setitem__("n_basis", 12), "field 'primitives[1].n_basis'"),
    (lambda d: d.__setitem__("format_version", 7), "field 'format_version': version 7 is not supported"),
    (lambda d: d["primitives"][0].pop("covariance"), "field 'primitives[0].covariance': missing"),
    (lambda d: d["primitives"][0].__setitem__("mean", [[1.0, 2.0]]), "field 'primitives[*].mean'"),
    (lambda d: d["primitives"][0].__setitem__("duration", -1.0), "field 'durations'"),
])
def test_bad_yaml_names_file_and_field(library, tmp_path, edit, message):
    path = _edit_yaml(library, tmp_path, edit)
    with pytest.raises(LibraryFormatError) as error:
        ProMPLibrary.load(path)
    assert str(path) in str(error.value) and message in str(error.value)


def test_bad_npz_names_file_and_field(library, tmp_path):
    covariances = library.stacked_covariances().copy()
    covariances[0, 0, 1] += 1.0
    path = _edit_npz(library, tmp_path, covariances=covariances)
    with pytest.raises(LibraryFormatError, match=r"lib\.npz: field 'covariances\[0\]' \(reach\): not symmetric"):
        ProMPLibrary.load(path)
    path = _edit_npz(library, tmp_path, means=library.stacked_means()[:, :, :5])
    with pytest.raises(LibraryFormatError, match=r"field 'means': shape \(2, 2, 5\), expected \(2, 2, 9\)"):
        ProMPLibrary.load(path)


def test_unreadable_files(tmp_path):
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(LibraryFormatError, match="junk.npz: not a readable .npz file"):
        ProMPLibrary.load(tmp_path / "junk.npz")
    (tmp_path / "junk.yaml").write_text("a: [unclosed")
    with pytest.raises(LibraryFormatError, match="junk.yaml: not a readable YAML file"):
        ProMPLibrary.load(tmp_path / "junk.yaml")
    with pytest.raises(LibraryFormatError, match="missing.npz: no such file"):
        ProMPLibrary.load(tmp_path / "missing.npz")
    with pytest.raises(LibraryFormatError, match="unknown library format '.txt'"):
        ProMPLibrary.load(tmp_path / "lib.txt")


def test_pickled_npz_is_refused(library, tmp_path):
    content = {k: np.asarray(v) for k, v in library.to_dict().items()}
    content["names"] = np.array(["reach", "wave"], dtype=object)
    np.savez(tmp_path / "lib.npz", **content)
    with pytest.raises(LibraryFormatError, match="not a readable .npz file"):
        ProMPLibrary.load(tmp_path / "lib.npz")


def test_npz_written_otherwise_by_numpy_still_loads(library, tmp_path):
    """Compressed, big-endian, Fortran-ordered, float32 or integral-float members are legitimate."""
    content = {k: np.asarray(v) for k, v in library.to_dict().items()}
    np.savez_compressed(tmp_path / "compressed.npz", **content)
    assert_same(library, ProMPLibrary.load(tmp_path / "compressed.npz"))
    variants = dict(content, covariances=np.asfortranarray(content["covariances"].astype(">f8")),
                    means=content["means"].astype(np.float32), n_basis=np.float64(9.0),
                    n_demos=content["n_demos"].astype(np.uint8), durations=content["durations"].astype(">f4"))
    np.savez(tmp_path / "variants.npz", **variants)
    loaded = ProMPLibrary.load(tmp_path / "variants.npz")
    np.testing.assert_array_equal(loaded.stacked_covariances(), library.stacked_covariances())
    np.testing.assert_array_equal(loaded.stacked_means(), library.stacked_means().astype(np.float32))
    assert loaded.basis.n_basis == 9 and [p.n_demos for p in loaded.primitives] == [5, 4]

# ------------------------------------------------------------------ atomic writes
class FullDisk:
    """A binary file that takes ``room`` bytes and then fails the way a full disk does."""

    def __init__(self, stream, room: int):
        self.stream, self.room = stream, room

    def write(self, data) -> int:
        if len(data) > self.room:
            self.stream.write(bytes(data[:self.room]))
            self.room = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(data)
        return self.stream.write(data)

    def __getattr__(self, name):
        return getattr(self.stream, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stream.close()


def fill_the_disk(monkeypatch, room: int = 200):
    """From now on the library module's files take ``room`` bytes, then fail with ENOSPC."""
    monkeypatch.setattr(library_module, "open", lambda *a, **k: FullDisk(builtins.open(*a, **k), room),
                        raising=False)


@pytest.mark.parametrize("name", ["lib.npz", "lib.yaml"])
def test_a_full_disk_leaves_the_old_library_and_no_partial_file(library, tmp_path, name, monkeypatch):
    path = tmp_path / name
    ProMPLibrary.train({"flat": [np.zeros(20), np.ones(20)]}, n_basis=4).save(path)
    before = path.read_bytes()
    fill_the_disk(monkeypatch)
    with pytest.raises(OSError) as error:
        library.save(path)
    assert error.value.errno == errno.ENOSPC and error.value.filename == str(path)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == [name]
    fresh = tmp_path / f"new_{name}"
    with pytest.raises(OSError, match="No space left on device"):
        library.save(fresh)
    assert not fresh.exists() and sorted(p.name for p in tmp_path.iterdir()) == [name]


def test_train_on_a_full_disk_exits_2_naming_the_file_and_keeps_the_old_one(library, tmp_path, capsys,
                                                                           monkeypatch):
    from promp_predictor_ros.cli import main

    demos = tmp_path / "demos.npz"
    np.savez(demos, **{f"up/{i}": np.c_[PHASE, PHASE ** 2] + 0.01 * i for i in range(3)})
    out = tmp_path / "old.yaml"
    library.save(out)
    before = out.read_bytes()
    fill_the_disk(monkeypatch)
    assert main(["train", str(demos), "--out", str(out), "--n-basis", "6"]) == 2
    err = capsys.readouterr().err
    assert err == f"promp-predictor: error: {out}: No space left on device\n"
    assert out.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["demos.npz", "old.yaml"]


def test_save_replaces_atomically_keeping_permissions(library, tmp_path):
    path = tmp_path / "lib.npz"
    library.save(path)
    os.chmod(path, 0o640)
    inode = path.stat().st_ino
    library.save(path)
    assert stat.S_IMODE(path.stat().st_mode) == 0o640 and path.stat().st_ino != inode
    umask = os.umask(0o022)
    try:
        library.save(tmp_path / "fresh.yaml")
    finally:
        os.umask(umask)
    assert stat.S_IMODE((tmp_path / "fresh.yaml").stat().st_mode) == 0o644
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fresh.yaml", "lib.npz"]
    assert_same(library, ProMPLibrary.load(path))


def test_save_into_a_missing_folder_names_the_file(library, tmp_path):
    with pytest.raises(OSError) as error:
        library.save(tmp_path / "missing" / "lib.npz")
    assert error.value.filename == str(tmp_path / "missing" / "lib.npz") and error.value.errno == errno.ENOENT


# ------------------------------------------------------- version 3: the demonstration statistics
def grown(library):
    """The fixture library grown online: one more demo of ``reach`` and a new primitive from one untimed demo."""
    more = np.stack([np.sin(2 * PHASE) + 0.03, PHASE ** 2 * 1.05], 1)
    new = np.stack([PHASE, 1 - PHASE ** 3], 1)
    return (library.add_demonstration("reach", more, np.linspace(0, 2.2, 80))
            .add_demonstration("learned_1", new))


def assert_same_statistics(a, b):
    assert_same(a, b)
    for p, q in zip(a.primitives, b.primitives):
        np.testing.assert_array_equal(p.statistics().weight_scatter, q.statistics().weight_scatter)
        assert p.statistics().timed_demos == q.statistics().timed_demos and p.duration_std == q.duration_std


@pytest.mark.parametrize("first, second", [("lib.npz", "lib.yaml"), ("lib.yaml", "lib.npz")])
def test_a_grown_library_round_trips_exactly_with_its_statistics(library, tmp_path, first, second):
    bigger = grown(library)
    assert bigger.names == ("reach", "wave", "learned_1") and bigger["reach"].n_demos == 6
    assert bigger["learned_1"].statistics().timed_demos == 0 and bigger["learned_1"].duration == 1.0
    bigger.save(tmp_path / first)
    loaded = ProMPLibrary.load(tmp_path / first)
    assert_same_statistics(bigger, loaded)
    loaded.save(tmp_path / second)
    assert_same_statistics(bigger, ProMPLibrary.load(tmp_path / second))


def test_version_3_files_carry_the_statistics(library, tmp_path):
    grown(library).save(tmp_path / "lib.yaml")
    document = yaml.safe_load((tmp_path / "lib.yaml").read_text())
    assert document["format_version"] >= 3
    entry = document["primitives"][2]
    assert entry["timed_demos"] == 0 and np.array(entry["weight_scatter"]).shape == (18, 18)
    assert not np.any(entry["weight_scatter"])                  # one demonstration: no scatter yet
    with np.load(library.save(tmp_path / "lib.npz")) as arrays:
        assert arrays["weight_scatters"].shape == (2, 18, 18) and arrays["timed_demos"].tolist() == [5, 4]


@pytest.mark.parametrize("version", [1, 2])
def test_older_versions_load_and_their_statistics_are_reconstructed(library, tmp_path, version):
    """A version 1 or 2 file has no statistics: they come back from mean, covariance and n_demos, so a
    demonstration added to its primitive gives what training on all of them gives."""
    dropped = ("timed_demos", "weight_scatters") + (("duration_stds",) if version == 1 else ())
    content = {k: np.asarray(v) for k, v in library.to_dict().items() if k not in dropped}
    content["format_version"] = np.asarray(version)
    np.savez(tmp_path / "old.npz", **content)
    old = ProMPLibrary.load(tmp_path / "old.npz")
    assert old["reach"].weight_scatter is None
    np.testing.assert_allclose(old["reach"].statistics().weight_scatter, library["reach"].weight_scatter,
                               rtol=1e-8, atol=1e-12 * np.abs(library["reach"].weight_scatter).max())
    assert old["reach"].statistics().timed_demos == 5
    more = np.stack([np.sin(2 * PHASE) - 0.02, PHASE ** 2 * 0.97], 1)
    updated = old.add_demonstration("reach", more, np.linspace(0, 2.0, 80))["reach"]
    retrained = library.add_demonstration("reach", more, np.linspace(0, 2.0, 80))["reach"]
    np.testing.assert_allclose(updated.covariance, retrained.covariance, rtol=1e-7,
                               atol=1e-10 * np.abs(retrained.covariance).max())
    np.testing.assert_allclose(updated.mean, retrained.mean, rtol=1e-12)
    old.save(tmp_path / "now.npz")                                  # saved as the current version
    with np.load(tmp_path / "now.npz") as arrays:
        assert int(arrays["format_version"]) == FORMAT_VERSION


def test_version_3_needs_the_statistics(library, tmp_path):
    content = {k: np.asarray(v) for k, v in library.to_dict().items() if k != "weight_scatters"}
    np.savez(tmp_path / "missing.npz", **content)
    with pytest.raises(LibraryFormatError, match=r"missing\.npz: field 'weight_scatters': missing"):
        ProMPLibrary.load(tmp_path / "missing.npz")
    library.save(tmp_path / "lib.yaml")
    document = yaml.safe_load((tmp_path / "lib.yaml").read_text())
    del document["primitives"][1]["timed_demos"]
    (tmp_path / "missing.yaml").write_text(yaml.safe_dump(document))
    with pytest.raises(LibraryFormatError, match=r"missing\.yaml: field 'primitives\[1\]\.timed_demos': missing"):
        ProMPLibrary.load(tmp_path / "missing.yaml")


@pytest.mark.parametrize("name", ["lib.npz", "lib.yaml"])
def test_a_failed_save_of_a_grown_library_leaves_the_old_file(library, tmp_path, name, monkeypatch):
    path = library.save(tmp_path / name)
    before = path.read_bytes()
    fill_the_disk(monkeypatch, room=1000)
    with pytest.raises(OSError, match="No space left on device"):
        grown(library).save(path)
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == [name]
    monkeypatch.undo()
    assert_same(ProMPLibrary.load(path), library)
