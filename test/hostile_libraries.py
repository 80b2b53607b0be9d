"""A corpus of hostile library files, written at test time (never committed).

``build_corpus(folder)`` writes one file per kind of attack on ``ProMPLibrary.load`` (issue 11:
huge counts and declared shapes, zip bombs, YAML alias bombs and deep nesting, wrong dtypes,
non-integral counts, out-of-range durations and magnitudes, ...) and returns them as
:class:`HostileFile` entries. Each must be refused with a ``LibraryFormatError`` whose one-line
message names the file and contains ``HostileFile.expected``: the field at fault, or, for a file
that is not a library at all, the kind of file it is not. The loader's, the CLI's and the node's
tests share it.
"""

from __future__ import annotations

import datetime
import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.lib import format as npy_format

from promp_predictor_ros.core import ProMPLibrary

PHASE = np.linspace(0.0, 1.0, 60)
#: The uncompressed size of the zip bomb's covariances member (it compresses about 1000:1).
ZIP_BOMB_BYTES = 64 * 2**20


@dataclass(frozen=True)
class HostileFile:
    name: str
    path: Path
    expected: str


def base_library() -> ProMPLibrary:
    """The valid library every hostile file is made from: 2 primitives, 2 DoFs, 9 basis functions."""
    rng = np.random.default_rng(3)
    demos = {"reach": [np.c_[np.sin(2 * PHASE) + rng.normal(0, .05), PHASE ** 2 * rng.uniform(.9, 1.1)]
                       for _ in range(4)],
             "wave": [np.c_[np.cos(5 * PHASE) * rng.uniform(.9, 1.1), -PHASE + rng.normal(0, .05)]
                      for _ in range(3)]}
    stamps = {"reach": [PHASE * 2.0] * 4, "wave": [PHASE * 1.5] * 3}
    return ProMPLibrary.train(demos, n_basis=9, timestamps=stamps, dof_names=["x", "y"])


# --------------------------------------------------------------------- writers
def _arrays(library: ProMPLibrary) -> dict:
    return {key: np.asarray(value) for key, value in library.to_dict().items()}


def _npy(array) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.asarray(array), allow_pickle=True)
    return buffer.getvalue()


def _npy_header(shape, descr: str, data: bytes = b"") -> bytes:
    """An .npy member whose header declares ``shape`` and ``descr``, followed by ``data`` (whatever its size)."""
    buffer = io.BytesIO()
    npy_format.write_array_header_1_0(buffer, {"descr": descr, "fortran_order": False, "shape": tuple(shape)})
    return buffer.getvalue() + data


def _zip(path: Path, members: dict, compression=zipfile.ZIP_STORED) -> Path:
    """An .npz of raw members: ``{key: bytes}`` written as ``key.npy``."""
    with zipfile.ZipFile(path, "w", compression=compression) as archive:
        for key, data in members.items():
            archive.writestr(f"{key}.npy", data)
    return path


def _npz(path: Path, library: ProMPLibrary, **changes) -> Path:
    arrays = _arrays(library)
    arrays.update(changes)
    return _zip(path, {key: _npy(value) for key, value in arrays.items() if value is not None})


def _document(library: ProMPLibrary, folder: Path) -> dict:
    library.save(folder / "base.yaml")
    return yaml.safe_load((folder / "base.yaml").read_text())


def _yaml(path: Path, document: dict) -> Path:
    path.write_text(yaml.safe_dump(document, sort_keys=False, width=120))
    return path


def _alias_bomb(levels: int = 9, width: int = 9) -> str:
    """A flow sequence of YAML anchors, each level ``width`` aliases of the one before (width**levels leaves)."""
    items = ["&l0 [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]"]
    items += [f"&l{i} [" + ", ".join([f"*l{i - 1}"] * width) + "]" for i in range(1, levels)]
    return "[" + ", ".join(items) + "]"


# ----------------------------------------------------------------------- corpus
def build_corpus(folder) -> list[HostileFile]:
    """Write the hostile files into ``folder`` (which must exist) and return them."""
    folder = Path(folder)
    library = base_library()
    arrays = _arrays(library)
    document = _document(library, folder)
    covariances, means = arrays["covariances"], arrays["means"]
    corpus = []

    def add(name: str, path: Path, expected: str):
        corpus.append(HostileFile(name, path, expected))

    def npz(name: str, expected: str, **changes):
        add(name, _npz(folder / f"{name}.npz", library, **changes), expected)

    def edited_yaml(name: str, expected: str, edit):
        edited = yaml.safe_load(yaml.safe_dump(document))
        edit(edited)
        add(name, _yaml(folder / f"{name}.yaml", edited), expected)

    def text_yaml(name: str, expected: str, text: str):
        path = folder / f"{name}.yaml"
        path.write_text(text)
        add(name, path, expected)

    base_text = (folder / "base.yaml").read_text()

    def basis_size(n_basis):
        def edit(d):
            d["basis"]["n_basis"] = n_basis
            for primitive in d["primitives"]:
                primitive["n_basis"] = n_basis
        return edit

    def first_primitive(**fields):
        def edit(d):
            d["primitives"][0].update(fields)
        return edit

    # Counts that would size a huge allocation.
    npz("npz_n_basis_1e9", "field 'n_basis'", n_basis=np.int64(10**9))
    edited_yaml("yaml_n_basis_1e9", "field 'n_basis'", basis_size(10**9))
    npz("npz_weights_beyond_limit", "field 'n_basis'", n_basis=np.int64(1000),
        dof_names=np.array([f"joint{i}" for i in range(256)]))
    npz("npz_100000_names", "field 'names'", names=np.array([f"primitive{i}" for i in range(100_000)]))
    add("npz_declared_names_shape_1e12", _zip(folder / "npz_declared_names_shape_1e12.npz", {
        **{k: _npy(v) for k, v in arrays.items() if k != "names"},
        "names": _npy_header((10**12,), "<U8")}), "field 'names'")
    add("npz_declared_covariances_7_tib", _zip(folder / "npz_declared_covariances_7_tib.npz", {
        **{k: _npy(v) for k, v in arrays.items() if k != "covariances"},
        "covariances": _npy_header((2, 10**6, 10**6), "<f8", covariances.tobytes()[:4096])}), "field 'covariances'")
    bomb = folder / "npz_zip_bomb.npz"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as archive:
        for key, value in arrays.items():
            if key != "covariances":
                archive.writestr(f"{key}.npy", _npy(value))
        with archive.open("covariances.npy", "w") as member:
            member.write(_npy(covariances))
            zeros = bytes(2**22)
            for _ in range(ZIP_BOMB_BYTES // len(zeros)):
                member.write(zeros)
    add("npz_zip_bomb", bomb, "field 'covariances'")
    add("npz_too_many_members", _zip(folder / "npz_too_many_members.npz", {
        **{k: _npy(v) for k, v in arrays.items()}, **{f"extra{i}": _npy(0.0) for i in range(70)}}),
        "zip directory")

    # Not an .npz, or not members numpy reads safely.
    path = folder / "npy_named_npz.npz"
    with open(path, "wb") as stream:
        np.save(stream, means)
    add("npy_named_npz", path, "not a readable .npz file")
    add("npz_bzip2_members", _zip(folder / "npz_bzip2_members.npz", {k: _npy(v) for k, v in arrays.items()},
                                  compression=zipfile.ZIP_BZIP2), "field '")
    npz("npz_pickled_names", "field 'names'", names=np.array(["reach", "wave"], dtype=object))
    npz("npz_missing_means", "field 'means': missing", means=None)
    add("npz_truncated_means", _zip(folder / "npz_truncated_means.npz", {
        **{k: _npy(v) for k, v in arrays.items() if k != "means"},
        "means": _npy_header(means.shape, "<f8", means.tobytes()[:10])}), "field 'means'")
    add("npz_names_beyond_unicode", _zip(folder / "npz_names_beyond_unicode.npz", {
        **{k: _npy(v) for k, v in arrays.items() if k != "names"},
        "names": _npy_header((2,), "<U1", b"\xff\xff\xff\xff" * 2)}), "field 'names'")
    npz("npz_structured_means", "field 'means'", means=np.zeros(means.shape, dtype=[("a", "<f8")]))

    # Wrong types of values.
    npz("npz_complex_covariances", "field 'covariances'", covariances=covariances.astype(np.complex128))
    npz("npz_datetime_durations", "field 'durations'",
        durations=np.array(["2024-01-01", "2024-01-02"], dtype="datetime64[D]"))
    npz("npz_bool_n_demos", "field 'n_demos'", n_demos=np.array([True, True]))
    npz("npz_n_basis_25_7", "field 'n_basis'", n_basis=np.float64(25.7))
    npz("npz_n_basis_text", "field 'n_basis'", n_basis=np.array("9"))
    edited_yaml("yaml_n_basis_25_7", "field 'n_basis'", basis_size(25.7))
    edited_yaml("yaml_datetime_duration", "field 'primitives[0].duration'",
                first_primitive(duration=datetime.date(2024, 1, 1)))
    text_yaml("yaml_impossible_date", "not a readable YAML file",
              base_text.replace("duration: ", "duration: 2001-13-45 #", 1))
    edited_yaml("yaml_quoted_number", "field 'primitives[0].duration'", first_primitive(duration="2.5"))
    edited_yaml("yaml_bool_n_demos", "field 'primitives[0].n_demos'", first_primitive(n_demos=True))
    edited_yaml("yaml_complex_covariance", "field 'primitives[0].covariance'",
                first_primitive(covariance=[["1+2j"] * 18 for _ in range(18)]))

    # Counts that are not positive integers, values out of range.
    npz("npz_n_demos_0", "field 'n_demos'", n_demos=np.array([0, 3]))
    npz("npz_n_demos_-3", "field 'n_demos'", n_demos=np.array([4, -3]))
    npz("npz_n_demos_2_5", "field 'n_demos'", n_demos=np.array([2.5, 3.0]))
    edited_yaml("yaml_n_demos_0", "field 'n_demos'", first_primitive(n_demos=0))
    edited_yaml("yaml_n_demos_-3", "field 'n_demos'", first_primitive(n_demos=-3))
    npz("npz_duration_1e-300", "field 'durations'", durations=np.array([1e-300, 1.5]))
    npz("npz_duration_1e300", "field 'durations'", durations=np.array([2.0, 1e300]))
    edited_yaml("yaml_duration_1e-300", "field 'durations'", first_primitive(duration=1e-300))
    edited_yaml("yaml_duration_1e300", "field 'durations'", first_primitive(duration=1e300))
    edited_yaml("yaml_duration_inf", "field 'durations'", first_primitive(duration=float("inf")))
    npz("npz_means_1e300", "field 'means'", means=np.full(means.shape, 1e300))
    npz("npz_covariances_1e300", "field 'covariances'", covariances=covariances + 1e300 * np.eye(18))
    edited_yaml("yaml_means_1e300", "field 'means'", first_primitive(mean=(np.full((2, 9), 1e300)).tolist()))
    edited_yaml("yaml_covariance_1e300", "field 'covariances'",
                first_primitive(covariance=(covariances[0] + 1e300 * np.eye(18)).tolist()))
    text_yaml("yaml_n_demos_5000_digits", "field 'primitives[0].n_demos'",
              base_text.replace("n_demos: 4", "n_demos: 1" + "0" * 5000, 1))
    npz("npz_nan_covariance", "field 'covariances'", covariances=np.where(np.eye(18, dtype=bool), np.nan,
                                                                          covariances))

    # Names.
    edited_yaml("yaml_inhomogeneous_dof_names", "field 'dof_names[1]'", lambda d: d.__setitem__("dof_names",
                                                                                                 ["x", ["y", "z"]]))
    edited_yaml("yaml_list_as_primitive_name", "field 'primitives[1].name'",
                lambda d: d["primitives"][1].__setitem__("name", ["wave", "again"]))
    npz("npz_name_with_newline", "field 'names[0]'", names=np.array(["reach\nforged line", "wave"]))
    edited_yaml("yaml_name_with_bell", "field 'primitives[0].name'", first_primitive(name="re\x07ach"))
    npz("npz_repeated_dof_names", "field 'dof_names'", dof_names=np.array(["x", "x"]))
    edited_yaml("yaml_ragged_mean", "field 'primitives[0].mean'", first_primitive(mean=[[0.0] * 9, [0.0] * 8]))

    # YAML structure.
    text_yaml("yaml_alias_bomb_in_mean", "field 'primitives[0].mean",
              base_text.replace("  mean:\n", f"  mean: {_alias_bomb()}\n  unused:\n", 1))
    text_yaml("yaml_alias_bomb_in_dof_names", "field 'dof_names",
              base_text.replace("dof_names:\n", f"dof_names: {_alias_bomb()}\nunused:\n", 1))
    text_yaml("yaml_nested_500_deep", "field 'primitives[0].mean[0]",
              base_text.replace("  mean:\n", "  mean: " + "[" * 500 + "]" * 500 + "\n  unused:\n", 1))
    text_yaml("yaml_nested_100_deep_block", "field 'primitives[0].mean[0]", base_text.replace(
        "  mean:\n", "  mean:\n" + "".join("  " * (i + 1) + "-\n" for i in range(100)) + "  unused:\n", 1))
    # libyaml's scanner refuses this nesting itself, before the loader's depth check sees it.
    text_yaml("yaml_nested_100000_deep", "not a readable YAML file",
              base_text.replace("  mean:\n", "  mean: " + "[" * 100_000 + "]" * 100_000 + "\n  unused:\n", 1))
    text_yaml("yaml_python_tag", "field 'primitives[0].mean'",
              base_text.replace("  mean:\n", "  mean: !!python/object/apply:os.system ['true']\n  unused:\n", 1))
    text_yaml("yaml_binary_tag", "field 'format'", base_text.replace("format: ", "format: !!binary aGVsbG8= #", 1))
    text_yaml("yaml_complex_key", "field 'basis'", base_text.replace("basis:\n", "basis:\n  ? [a, b]\n  : 1\n", 1))
    text_yaml("yaml_two_documents", "not a readable YAML file", base_text + "---\n" + base_text)
    text_yaml("yaml_400000_values", "values in the file",
              base_text.replace("  mean:\n", "  mean: [" + "0, " * 400_000 + "0]\n  unused:\n", 1))
    edited_yaml("yaml_1001_primitives", "field 'primitives'", lambda d: d.__setitem__("primitives", [
        {"name": f"p{i}", "duration": 1.0, "n_demos": 1, "mean": [], "covariance": []} for i in range(1001)]))
    text_yaml("yaml_root_is_a_list", "field '<root>'", "- 1\n- 2\n")
    text_yaml("yaml_17_mib", "larger than the limit", "#" * (17 * 2**20))
    return corpus
