"""Reading demonstrations and test trajectories (with their time stamps) from ``.npz`` files and CSV files."""

from __future__ import annotations

import csv
import zipfile
from pathlib import Path

import numpy as np


class DataError(ValueError):
    """Input data that cannot be used; the message names the file and what is wrong."""


def _checked(array, label: str) -> np.ndarray:
    try:
        x = np.asarray(array, dtype=float)
    except (TypeError, ValueError):
        raise DataError(f"{label}: not numeric") from None
    if x.ndim not in (1, 2) or x.shape[0] < 2:
        raise DataError(f"{label}: expected shape (T,) or (T, D) with T >= 2, got {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = int(np.argwhere(~np.isfinite(x.reshape(x.shape[0], -1)))[0][0])
        raise DataError(f"{label}: NaN or Inf at sample {bad}")
    return x[:, None] if x.ndim == 1 else x


def read_npz(path) -> dict:
    """All arrays of an ``.npz`` file (no pickles), keyed as stored."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as error:
        raise DataError(f"{path}: not a readable .npz file ({error})") from None


#: Suffix of the key of a trajectory's time stamps in an ``.npz`` of test trajectories: ``<name>/t`` beside ``<name>``.
STAMPS_SUFFIX = "/t"


def load_trajectories(path):
    """Test trajectories and the time stamps of those that have them.

    ``path`` is an ``.npz`` whose every key is a trajectory (T,) or (T, D),
    but keys ``<name>/t``: the stamps (T,) in seconds of trajectory ``<name>``;
    or a ``.csv`` file (one trajectory, named by the file's stem) or a folder of
    them, each with a header row and an optional first column ``t`` of stamps.

    Returns
    -------
    trajectories : dict of str to ndarray (T, D)
    stamps : dict of str to ndarray (T,), strictly increasing; only the trajectories that have them
    """
    path = Path(path)
    if path.is_dir() or path.suffix.lower() == ".csv":
        return _load_csv_trajectories(path)
    arrays = read_npz(path)
    trajectories = {key: value for key, value in arrays.items() if not key.endswith(STAMPS_SUFFIX)}
    if not trajectories:
        raise DataError(f"{path}: holds no trajectories")
    trajectories = {key: _checked(value, f"{path}: trajectory '{key}'") for key, value in trajectories.items()}
    stamps = {}
    for key, value in arrays.items():
        if not key.endswith(STAMPS_SUFFIX):
            continue
        name = key[:-len(STAMPS_SUFFIX)]
        if name not in trajectories:
            raise DataError(f"{path}: time stamps '{key}' of no trajectory '{name}'")
        stamps[name] = check_stamps(value, trajectories[name].shape[0], f"{path}: time stamps '{key}'")
    return trajectories, stamps


def check_stamps(array, n_samples: int, label: str = "time stamps") -> np.ndarray:
    """``array`` as float stamps (n_samples,), or DataError unless finite, strictly increasing, one per sample."""
    try:
        t = np.asarray(array, dtype=float)
    except (TypeError, ValueError):
        raise DataError(f"{label}: not numeric") from None
    if t.shape != (n_samples,):
        raise DataError(f"{label}: expected shape ({n_samples},), one stamp per sample, got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise DataError(f"{label}: NaN or Inf at sample {int(np.argwhere(~np.isfinite(t))[0][0])}")
    steps = np.diff(t)
    if np.any(steps <= 0):
        raise DataError(f"{label}: must increase, but does not after sample {int(np.argwhere(steps <= 0)[0][0])}")
    return t


def _load_csv_trajectories(path: Path):
    if path.is_dir():
        files = sorted(path.glob("*.csv"))
        if not files:
            raise DataError(f"{path}: no .csv files")
    elif path.is_file():
        files = [path]
    else:
        raise DataError(f"{path}: no such file")
    trajectories, stamps = {}, {}
    for file in files:
        header, table = _read_csv_table(file)
        has_time = header[0].lower() == "t"
        trajectories[file.stem] = _checked(table[:, 1:] if has_time else table, str(file))
        if has_time:
            stamps[file.stem] = check_stamps(table[:, 0], table.shape[0], f"{file}: column t")
    return trajectories, stamps


def _read_csv_table(file: Path):
    """The header (names) and the values (T, columns) of a CSV file with a header row."""
    try:
        with open(file, newline="", encoding="utf-8") as stream:
            rows = list(csv.reader(stream))
    except (OSError, UnicodeDecodeError) as error:
        raise DataError(f"{file}: cannot be read ({error})") from None
    if len(rows) < 3:
        raise DataError(f"{file}: needs a header row and at least two samples")
    header = [h.strip() for h in rows[0]]
    try:
        table = np.array([[float(cell) for cell in row] for row in rows[1:] if row], dtype=float)
    except ValueError:
        raise DataError(f"{file}: a value is not a number") from None
    if table.ndim != 2 or table.shape[1] != len(header):
        raise DataError(f"{file}: rows do not all have the {len(header)} columns of the header")
    if header[0].lower() == "t" and table.shape[1] < 2:
        raise DataError(f"{file}: a column t and no values")
    return header, table


def load_demos(path):
    """Demonstrations grouped by primitive.

    ``path`` is an ``.npz`` whose keys are ``<primitive>/<demo>`` or a folder of
    ``<primitive>/<demo>.csv`` files (a header row; an optional first column
    ``t`` of time stamps in seconds).

    Returns
    -------
    demos : dict of str to list of ndarray (T_j, D)
    timestamps : dict of str to list of ndarray, or None when no demo had time stamps
    dof_names : list of str or None (from the CSV header)
    """
    path = Path(path)
    if path.is_dir():
        return _load_csv_folder(path)
    demos: dict = {}
    for key, value in read_npz(path).items():
        primitive, sep, demo = key.partition("/")
        if not sep or not primitive or not demo:
            raise DataError(f"{path}: key '{key}' is not of the form <primitive>/<demo>")
        demos.setdefault(primitive, []).append(_checked(value, f"{path}: demo '{key}'"))
    if not demos:
        raise DataError(f"{path}: holds no demonstrations")
    _check_dofs(path, demos)
    return demos, None, None


def _load_csv_folder(folder: Path):
    demos, stamps, header_names = {}, {}, None
    files = sorted(folder.glob("*/*.csv"))
    if not files:
        raise DataError(f"{folder}: no <primitive>/<demo>.csv files")
    for file in files:
        header, table = _read_csv_table(file)
        has_time = header[0].lower() == "t"
        values = _checked(table[:, 1:] if has_time else table, str(file))
        names = header[1:] if has_time else header
        if header_names is None:
            header_names = names
        elif names != header_names:
            raise DataError(f"{file}: columns {names} differ from {header_names}")
        primitive = file.parent.name
        demos.setdefault(primitive, []).append(values)
        if has_time:
            t = table[:, 0]
            if np.any(np.diff(t) < 0) or t[-1] <= t[0]:
                raise DataError(f"{file}: column t must increase")
            stamps.setdefault(primitive, []).append(t)
    if stamps and any(len(stamps.get(p, [])) != len(d) for p, d in demos.items()):
        raise DataError(f"{folder}: either every CSV or none has a t column")
    _check_dofs(folder, demos)
    return demos, (stamps or None), header_names


def _check_dofs(path, demos: dict) -> None:
    dofs = {x.shape[1] for group in demos.values() for x in group}
    if len(dofs) > 1:
        raise DataError(f"{path}: demonstrations have different numbers of DoFs {sorted(dofs)}")
