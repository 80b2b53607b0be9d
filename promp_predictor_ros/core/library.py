"""A library of ProMPs on one shared basis, stored as ``.npz`` or ``.yaml``."""

from __future__ import annotations

import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import yaml

from .basis import RBFBasis
from .promp import DEFAULT_RIDGE, ProMP, train_promp

FORMAT_NAME = "promp_predictor_ros/library"
FORMAT_VERSION = 2
#: Versions the reader knows: version 1 has no ``duration_stds`` (read as 0).
READABLE_VERSIONS = (1, 2)


class LibraryFormatError(ValueError):
    """A library file that cannot be read; the message names the file and the field."""


class ProMPLibrary:
    """N named primitives sharing one basis and one set of DoF names.

    Parameters
    ----------
    primitives : sequence of ProMP
        At least one primitive; all with the same basis size and DoF names,
        and unique names.
    basis : RBFBasis
        The basis every primitive's weights refer to.
    """

    def __init__(self, primitives: Sequence[ProMP], basis: RBFBasis):
        primitives = list(primitives)
        if not primitives:
            raise ValueError("a library needs at least one primitive")
        names = [p.name for p in primitives]
        if len(set(names)) != len(names):
            raise ValueError(f"primitive names must be unique, got {names}")
        first = primitives[0]
        for p in primitives:
            if p.n_basis != basis.n_basis:
                raise ValueError(f"primitive {p.name!r} has {p.n_basis} weights per DoF, "
                                 f"the basis has {basis.n_basis}")
            if p.dof_names != first.dof_names:
                raise ValueError(f"primitive {p.name!r} has DoFs {list(p.dof_names)}, "
                                 f"primitive {first.name!r} has {list(first.dof_names)}")
        self.primitives = primitives
        self.basis = basis

    # ------------------------------------------------------------------ queries
    @property
    def names(self) -> tuple:
        return tuple(p.name for p in self.primitives)

    @property
    def dof_names(self) -> tuple:
        return self.primitives[0].dof_names

    @property
    def n_dofs(self) -> int:
        return self.primitives[0].n_dofs

    @property
    def duration(self) -> float:
        """Mean of the primitives' durations in seconds: the a-priori movement duration."""
        return float(np.mean([p.duration for p in self.primitives]))

    def durations(self) -> tuple[np.ndarray, np.ndarray]:
        """Each primitive's mean duration and its standard deviation over the demonstrations, s, each (N,)."""
        return (np.array([p.duration for p in self.primitives]),
                np.array([p.duration_std for p in self.primitives]))

    def __len__(self) -> int:
        return len(self.primitives)

    def __getitem__(self, name: str) -> ProMP:
        return self.primitives[self.names.index(name)]

    def stacked_means(self) -> np.ndarray:
        """Weight means of all primitives, shape (N, D, M)."""
        return np.stack([p.mean for p in self.primitives])

    def stacked_covariances(self) -> np.ndarray:
        """Full weight covariances of all primitives, shape (N, D*M, D*M)."""
        return np.stack([p.covariance for p in self.primitives])

    def stacked_block_covariances(self) -> np.ndarray:
        """Per-DoF diagonal blocks of every primitive's weight covariance, shape (N, D, M, M)."""
        return np.stack([p.block_covariances() for p in self.primitives])

    def data_scale(self) -> np.ndarray:
        """Per-DoF range of the primitives' mean trajectories, shape (D,).

        The predictors express their noise parameters in these units so that one
        set of defaults serves joint angles in radians and points in millimetres.
        A DoF whose primitives are all constant gets scale 1.
        """
        psi = self.basis(np.linspace(0.0, 1.0, 201))
        trajectories = np.einsum("tm,ndm->ntd", psi, self.stacked_means())
        span = trajectories.max(axis=(0, 1)) - trajectories.min(axis=(0, 1))
        return np.where(span > 0, span, 1.0)

    # ----------------------------------------------------------------- training
    @classmethod
    def train(cls, demos: Mapping[str, Sequence[np.ndarray]], n_basis: int = 25,
              timestamps: Mapping[str, Sequence[np.ndarray]] | None = None,
              dof_names: Sequence[str] | None = None, ridge: float = DEFAULT_RIDGE) -> ProMPLibrary:
        """Train one primitive per key of ``demos`` (see :func:`train_promp`)."""
        basis = RBFBasis(n_basis)
        primitives = [train_promp(name, group, basis,
                                  timestamps=None if timestamps is None else timestamps.get(name),
                                  dof_names=dof_names, ridge=ridge)
                      for name, group in demos.items()]
        if not primitives:
            raise ValueError("no demonstrations to train from")
        return cls(primitives, basis)

    # ---------------------------------------------------------------------- I/O
    def to_dict(self) -> dict:
        """The library as plain arrays: the content of both file formats."""
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "n_basis": self.basis.n_basis,
            "dof_names": list(self.dof_names),
            "names": list(self.names),
            "durations": np.array([p.duration for p in self.primitives]),
            "duration_stds": np.array([p.duration_std for p in self.primitives]),
            "n_demos": np.array([p.n_demos for p in self.primitives]),
            "means": self.stacked_means(),
            "covariances": self.stacked_covariances(),
        }

    def save(self, path) -> Path:
        """Write the library; the suffix (``.npz`` or ``.yaml``/``.yml``) picks the format."""
        path = Path(path)
        content = self.to_dict()
        suffix = path.suffix.lower()
        if suffix == ".npz":
            with open(path, "wb") as stream:
                np.savez(stream, **{key: np.asarray(value) for key, value in content.items()})
        elif suffix in (".yaml", ".yml"):
            document = {
                "format": FORMAT_NAME,
                "format_version": FORMAT_VERSION,
                "basis": {"type": "normalized_gaussian_rbf", "n_basis": content["n_basis"]},
                "dof_names": content["dof_names"],
                "primitives": [
                    {"name": p.name, "duration": float(p.duration), "duration_std": float(p.duration_std),
                     "n_demos": int(p.n_demos),
                     "n_basis": p.n_basis,
                     "mean": p.mean.tolist(), "covariance": p.covariance.tolist()}
                    for p in self.primitives],
            }
            with open(path, "w", encoding="utf-8") as stream:
                yaml.safe_dump(document, stream, sort_keys=False, width=120)
        else:
            raise ValueError(f"{path}: unknown library format {path.suffix!r} (use .npz or .yaml)")
        return path

    @classmethod
    def load(cls, path) -> ProMPLibrary:
        """Read and validate a library file; a bad file raises :class:`LibraryFormatError`."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".npz", ".yaml", ".yml"):
            raise LibraryFormatError(f"{path}: unknown library format {path.suffix!r} (use .npz or .yaml)")
        if not path.is_file():
            raise LibraryFormatError(f"{path}: no such file")
        try:
            content = _read_npz(path) if suffix == ".npz" else _read_yaml(path)
            return _from_content(content)
        except LibraryFormatError as error:
            raise LibraryFormatError(f"{path}: {error}") from None


def _read_npz(path: Path) -> dict:
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as error:
        raise LibraryFormatError(f"not a readable .npz file ({error})") from None


def _read_yaml(path: Path) -> dict:
    try:
        with open(path, encoding="utf-8") as stream:
            document = yaml.safe_load(stream)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise LibraryFormatError(f"not a readable YAML file ({type(error).__name__})") from None
    if not isinstance(document, dict):
        raise LibraryFormatError("field '<root>': expected a mapping")
    primitives = _field(document, "primitives")
    if not isinstance(primitives, list) or not primitives:
        raise LibraryFormatError("field 'primitives': expected a non-empty list")
    basis = _field(document, "basis")
    if not isinstance(basis, dict):
        raise LibraryFormatError("field 'basis': expected a mapping")
    if basis.get("type", "normalized_gaussian_rbf") != "normalized_gaussian_rbf":
        raise LibraryFormatError(f"field 'basis.type': unsupported basis {basis.get('type')!r}")
    n_basis = _field(basis, "n_basis", "basis.n_basis")
    for i, entry in enumerate(primitives):
        if not isinstance(entry, dict):
            raise LibraryFormatError(f"field 'primitives[{i}]': expected a mapping")
        for key in ("name", "duration", "n_demos", "mean", "covariance"):
            _field(entry, key, f"primitives[{i}].{key}")
        if entry.get("n_basis", n_basis) != n_basis:
            raise LibraryFormatError(f"field 'primitives[{i}].n_basis': {entry.get('n_basis')!r} differs "
                                     f"from the shared basis.n_basis {n_basis!r}")

    def stacked(key):
        try:
            return np.array([np.asarray(entry[key], dtype=float) for entry in primitives])
        except (TypeError, ValueError):
            raise LibraryFormatError(f"field 'primitives[*].{key}': not numbers, or not of one shape "
                                     "in every primitive") from None

    return {
        "format": document.get("format"),
        "format_version": _field(document, "format_version"),
        "n_basis": n_basis,
        "dof_names": _field(document, "dof_names"),
        "names": [entry["name"] for entry in primitives],
        "durations": stacked("duration"),
        **({"duration_stds": stacked("duration_std")} if all("duration_std" in e for e in primitives) else {}),
        "n_demos": stacked("n_demos"),
        "means": stacked("mean"),
        "covariances": stacked("covariance"),
    }


def _field(mapping: dict, key: str, label: str | None = None):
    if key not in mapping:
        raise LibraryFormatError(f"field '{label or key}': missing")
    return mapping[key]


def _from_content(content: dict) -> ProMPLibrary:
    for key in ("format_version", "n_basis", "dof_names", "names", "durations", "n_demos",
                "means", "covariances"):
        _field(content, key)
    fmt = content.get("format")
    if fmt is not None and str(np.asarray(fmt)) != FORMAT_NAME:
        raise LibraryFormatError(f"field 'format': expected {FORMAT_NAME!r}, got {str(np.asarray(fmt))!r}")
    try:
        version = int(np.asarray(content["format_version"]))
    except (TypeError, ValueError):
        raise LibraryFormatError("field 'format_version': not an integer") from None
    if version not in READABLE_VERSIONS:
        raise LibraryFormatError(f"field 'format_version': version {version} is not supported "
                                 f"(this reader knows {', '.join(map(str, READABLE_VERSIONS))})")
    try:
        n_basis = int(np.asarray(content["n_basis"]))
        basis = RBFBasis(n_basis)
    except (TypeError, ValueError):
        raise LibraryFormatError(f"field 'n_basis': expected an integer >= 2, "
                                 f"got {np.asarray(content['n_basis'])!r}") from None
    names = [str(n) for n in np.asarray(content["names"]).reshape(-1)]
    dof_names = [str(n) for n in np.asarray(content["dof_names"]).reshape(-1)]
    n_prims, n_dofs = len(names), len(dof_names)
    if n_prims == 0:
        raise LibraryFormatError("field 'names': no primitives")
    if n_dofs == 0:
        raise LibraryFormatError("field 'dof_names': no DoFs")
    if len(set(names)) != n_prims:
        raise LibraryFormatError(f"field 'names': primitive names are not unique: {names}")
    size = n_dofs * n_basis
    expected = {"durations": (n_prims,), "duration_stds": (n_prims,), "n_demos": (n_prims,),
                "means": (n_prims, n_dofs, n_basis), "covariances": (n_prims, size, size)}
    if version == 1:                                   # no duration spread in version 1
        content = {**content, "duration_stds": np.zeros(n_prims)}
    _field(content, "duration_stds")
    arrays = {}
    for key, shape in expected.items():
        try:
            value = np.asarray(content[key], dtype=float)
        except (TypeError, ValueError):
            raise LibraryFormatError(f"field '{key}': not numeric") from None
        if value.shape != shape:
            raise LibraryFormatError(f"field '{key}': shape {value.shape}, expected {shape} for "
                                     f"{n_prims} primitives, {n_dofs} DoFs and the shared basis of "
                                     f"{n_basis} functions")
        if not np.all(np.isfinite(value)):
            raise LibraryFormatError(f"field '{key}': contains NaN or Inf")
        arrays[key] = value
    if np.any(arrays["durations"] <= 0):
        raise LibraryFormatError("field 'durations': every duration must be > 0 s")
    if np.any(arrays["duration_stds"] < 0):
        raise LibraryFormatError("field 'duration_stds': every duration standard deviation must be >= 0 s")
    primitives = []
    for i, name in enumerate(names):
        covariance = arrays["covariances"][i]
        if not np.allclose(covariance, covariance.T, rtol=1e-10, atol=1e-12):
            raise LibraryFormatError(f"field 'covariances[{i}]' ({name}): not symmetric")
        try:
            np.linalg.cholesky(covariance)
        except np.linalg.LinAlgError:
            raise LibraryFormatError(f"field 'covariances[{i}]' ({name}): not positive definite") from None
        primitives.append(ProMP(name=name, mean=arrays["means"][i], covariance=covariance,
                                dof_names=tuple(dof_names), duration=float(arrays["durations"][i]),
                                n_demos=int(arrays["n_demos"][i]),
                                duration_std=float(arrays["duration_stds"][i])))
    return ProMPLibrary(primitives, basis)
