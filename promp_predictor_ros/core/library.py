"""A library of ProMPs on one shared basis, stored as ``.npz`` or ``.yaml``.

Reading a file refuses before it allocates: the counts and sizes a file declares are checked
against the bounds below before the arrays they size are read, and every refusal is a
:class:`LibraryFormatError` naming the file and the field. Writing is atomic: a temporary file
beside the target, renamed over it once complete.
"""

from __future__ import annotations

import math
import os
import secrets
import stat
import struct
import tokenize
import zipfile
import zlib
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.lib import format as npy_format

from .basis import RBFBasis
from .parameters import METHODS
from .promp import DEFAULT_RIDGE, ProMP, demo_weights, regularized_covariance, train_promp

FORMAT_NAME = "promp_predictor_ros/library"
FORMAT_VERSION = 4
#: Versions the reader knows: version 1 has no ``duration_stds`` (read as 0); versions 1 and 2 have no
#: demonstration statistics (``timed_demos``, ``weight_scatters``: reconstructed from the covariance); versions
#: 1 to 3 have no live-timing calibration spreads (their one spread serves both feeds) and no ``duration_errors``
#: (both optional in version 4).
READABLE_VERSIONS = (1, 2, 3, 4)

# Bounds of a library file; a file outside them is refused (README, "Library files").
#: Primitives in one library.
MAX_PRIMITIVES = 1000
#: DoFs of a library.
MAX_DOFS = 256
#: Basis functions per DoF (the basis needs at least 2).
MAX_N_BASIS = 1000
#: Weights of one primitive, DoFs x basis functions; its covariance is the square of this.
MAX_WEIGHTS = 4096
#: The library's arrays (durations, demo counts, means, covariances) as float64.
MAX_ARRAY_BYTES = 256 * 2**20
#: Characters of one primitive or DoF name (printable characters only).
MAX_NAME_LENGTH = 256
#: Demonstrations behind one primitive (at least 1).
MAX_DEMOS = 10**9
#: Primitive durations in seconds.
MIN_DURATION, MAX_DURATION = 1e-3, 1e5
#: Largest absolute value of a weight mean or a weight covariance entry (of a weight scatter entry: this
#: times the primitive's n_demos).
MAX_MAGNITUDE = 1e12
#: Tolerances of the covariance symmetry check (numpy.allclose of Sigma and Sigma^T).
SYMMETRY_RTOL, SYMMETRY_ATOL = 1e-10, 1e-12
#: A weight scatter must be positive semi-definite: positive definite once this times its largest diagonal
#: entry is added to the diagonal.
SCATTER_PSD_TOLERANCE = 1e-9
#: Least per-DoF factor of the one-demonstration prior covariance (:meth:`ProMPLibrary.one_demo_covariance`).
PRIOR_MIN_SCALE = 1e-3
#: The one-demonstration prior is this times the scaled pooled covariance: a new execution differs from the one
#: demonstration by the spread of both (Sigma + Sigma), as the mean is that demonstration, not the shape's mean.
PRIOR_INFLATION = 2.0
#: Size of a .yaml library, and how deeply its lists and mappings may nest.
MAX_YAML_BYTES = 16 * 2**20
MAX_YAML_DEPTH = 10
#: Values (numbers, names, lists, mappings) in a .yaml library, and characters in one value.
MAX_YAML_NODES = 300_000
MAX_YAML_SCALAR_LENGTH = 1024
#: Entries and size of an .npz file's zip directory.
MAX_NPZ_MEMBERS = 64
MAX_NPZ_DIRECTORY_BYTES = 64 * 2**10
#: Uncompressed size of an .npz member holding a scalar or a name list.
MAX_NPZ_SMALL_MEMBER_BYTES = 2 * 2**20
#: Room for an .npy header in front of an array's data in an .npz member.
NPY_HEADER_BYTES = 64 * 2**10
#: The leads (phase ahead of a prediction) of an optional calibration spread (``calibration_spreads``).
SPREAD_LEADS = np.linspace(0.0, 1.0, 11)
#: The observed phase from which each row of a calibration spread applies (row r from the r-th on).
SPREAD_ROW_PHASES = (0.0, 0.5)
#: Bounds of a calibration spread's factors.
MIN_SPREAD, MAX_SPREAD = 1e-6, 1e6
#: The phases (time over the estimated duration) of an optional learned duration error (``duration_errors``).
DURATION_ERROR_PHASES = np.linspace(0.0, 1.0, 11)
#: Largest learned relative duration error.
MAX_DURATION_ERROR = 10.0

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
    calibration_spreads : mapping of method name to array (R, D, len(SPREAD_LEADS)), optional
        Per method, the factor on the raw variance at each lead of :data:`SPREAD_LEADS` learned by
        leave-one-demo-out prediction with the true phase (:func:`~.calibration.leave_one_out_spreads`), a row
        per range of the observed phase (:data:`SPREAD_ROW_PHASES`, R rows); the calibration layer starts from
        it. A spread (D, len(SPREAD_LEADS)), as written before the rows, applies to every observed phase.
        Stored in the file when present (an optional field of format version 2).
    live_calibration_spreads : mapping of method name to array, optional
        The same learned with the duration estimated online (the shapes of ``calibration_spreads``), for bands
        fed by time with an estimated duration (:meth:`calibration_spread`). Stored in the file when present
        (an optional field of format version 4).
    duration_errors : array (len(DURATION_ERROR_PHASES),), optional
        The library method's relative error of its live duration estimate beyond the estimate's own std, at the
        phases :data:`DURATION_ERROR_PHASES`, learned by leave-one-demo-out
        (:func:`~.timing.leave_one_out_duration_errors`); None: none (the estimate's std alone). Stored in the
        file when present (an optional field of format version 4).
    """

    def __init__(self, primitives: Sequence[ProMP], basis: RBFBasis, calibration_spreads: Mapping | None = None,
                 live_calibration_spreads: Mapping | None = None, duration_errors=None):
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
        self.calibration_spreads = _checked_spreads(calibration_spreads, len(first.dof_names), "calibration spread")
        self.live_calibration_spreads = _checked_spreads(live_calibration_spreads, len(first.dof_names),
                                                         "live calibration spread")
        self.duration_errors = None if duration_errors is None else checked_duration_errors(duration_errors)

    def replaced(self, **changes) -> ProMPLibrary:
        """This library with the constructor arguments in ``changes`` (``primitives``, ``basis``,
        ``calibration_spreads``, ``live_calibration_spreads``, ``duration_errors``) replaced, the others kept."""
        fields = dict(primitives=self.primitives, basis=self.basis, calibration_spreads=self.calibration_spreads,
                      live_calibration_spreads=self.live_calibration_spreads, duration_errors=self.duration_errors)
        unknown = set(changes) - set(fields)
        if unknown:
            raise TypeError(f"unknown library field(s) {', '.join(sorted(unknown))}")
        return ProMPLibrary(**{**fields, **changes})

    # ------------------------------------------------------------------ queries
    def calibration_spread(self, method: str, live: bool = False) -> np.ndarray | None:
        """The method's calibration spread (R, D, L) for bands fed by the true phase, or (``live``) by time with
        the duration estimated online: the live one where the library has it, else the one spread (a file
        before version 4 has one for both); None without a spread for the method."""
        if live and method in self.live_calibration_spreads:
            return self.live_calibration_spreads[method]
        return self.calibration_spreads.get(method)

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

    # ------------------------------------------------------------------ growing
    def one_demo_covariance(self, weights: np.ndarray) -> np.ndarray:
        """The prior weight covariance of a primitive made from one demonstration with ``weights`` (D, M).

        The shrinkage prior: the library's pooled covariance (the mean of its primitives'
        covariances), each DoF scaled by the new demonstration's range over the library's range
        (:meth:`data_scale`; both of mean trajectories on the same grid), at least
        :data:`PRIOR_MIN_SCALE`, times :data:`PRIOR_INFLATION`, then regularized as a trained
        covariance is. The second demonstration replaces it by the sample covariance.
        """
        psi = self.basis(np.linspace(0.0, 1.0, 201))
        trajectory = psi @ np.asarray(weights, dtype=float).T                      # (T, D)
        ratio = np.maximum((trajectory.max(axis=0) - trajectory.min(axis=0)) / self.data_scale(), PRIOR_MIN_SCALE)
        factor = np.repeat(ratio, self.basis.n_basis)                             # per stacked weight
        pooled = self.stacked_covariances().mean(axis=0)
        return regularized_covariance(PRIOR_INFLATION * pooled * np.outer(factor, factor))

    def add_demonstration(self, name: str, values, stamps=None) -> ProMPLibrary:
        """The library with one more demonstration of primitive ``name``; this library is unchanged.

        An existing primitive's statistics are updated (:meth:`ProMP.with_demonstration`: the same
        primitive as training on all its demonstrations, to rounding); a new name becomes a new
        primitive of one demonstration, its covariance :meth:`one_demo_covariance`.

        Parameters
        ----------
        name : str
        values : array_like, (T,) or (T, D)
            The demonstration, one row per sample; without ``stamps`` sampled uniformly over the movement.
        stamps : array_like (T,), optional
            Time stamps in seconds: the phase of each sample and the duration.

        Raises
        ------
        ValueError
            A bad demonstration (as :func:`train_promp` says), a name that is not a printable string of at
            most :data:`MAX_NAME_LENGTH` characters, or a library already holding :data:`MAX_PRIMITIVES`.
        """
        if not isinstance(name, str) or not name or len(name) > MAX_NAME_LENGTH or not name.isprintable():
            raise ValueError(f"a primitive name must be 1 to {MAX_NAME_LENGTH} printable characters, got {name!r}")
        known = name in self.names
        index = self[name].n_demos if known else 0
        weights, duration = demo_weights(name, index, values, self.basis, stamps, n_dofs=self.n_dofs)
        primitives = list(self.primitives)
        if known:
            at = self.names.index(name)
            primitives[at] = primitives[at].with_demonstration(weights, duration)
        else:
            if len(self) >= MAX_PRIMITIVES:
                raise ValueError(f"the library has {len(self)} primitives, the limit of a library file")
            primitives.append(ProMP(name=name, mean=weights, covariance=self.one_demo_covariance(weights),
                                    dof_names=self.dof_names, duration=1.0 if duration is None else duration,
                                    n_demos=1, weight_scatter=np.zeros((weights.size, weights.size)),
                                    timed_demos=int(duration is not None)))
        return self.replaced(primitives=primitives)

    # ---------------------------------------------------------------------- I/O
    def to_dict(self) -> dict:
        """The library as plain arrays: the content of both file formats."""
        statistics = [p.statistics() for p in self.primitives]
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
            "timed_demos": np.array([s.timed_demos for s in statistics]),
            "weight_scatters": np.stack([s.weight_scatter for s in statistics]),
            **{_spread_field(method): spread for method, spread in self.calibration_spreads.items()},
            **{_live_spread_field(method): spread for method, spread in self.live_calibration_spreads.items()},
            **_duration_errors_fields(self.duration_errors),
        }

    def save(self, path) -> Path:
        """Write the library atomically; the suffix (``.npz`` or ``.yaml``/``.yml``) picks the format.

        A library that :meth:`load` would refuse (outside the file bounds) raises
        :class:`LibraryFormatError` and nothing is written. The file is written to a temporary
        name beside ``path`` and renamed over it when complete, so a failure (a full disk) leaves
        an existing ``path`` as it was and no partial file; its OSError names ``path``.
        """
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".npz", ".yaml", ".yml"):
            raise ValueError(f"{path}: unknown library format {path.suffix!r} (use .npz or .yaml)")
        content = self.to_dict()
        try:
            _assemble(_layout(FORMAT_NAME, FORMAT_VERSION, content["n_basis"], content["names"],
                              content["dof_names"]),
                      {key: np.asarray(value, dtype=np.float64) for key, value in content.items()
                       if key in _ARRAY_FIELDS or key in _SPREAD_FIELDS or key in _LIVE_SPREAD_FIELDS
                       or key == DURATION_ERRORS_FIELD})
        except LibraryFormatError as error:
            raise LibraryFormatError(f"{path}: not written, outside the bounds of a library file: "
                                     f"{error}") from None
        if suffix == ".npz":
            arrays = {key: np.asarray(value) for key, value in content.items()}
            write_atomically(path, lambda stream: np.savez(stream, **arrays))
        else:
            document = {
                "format": FORMAT_NAME,
                "format_version": FORMAT_VERSION,
                "basis": {"type": "normalized_gaussian_rbf", "n_basis": content["n_basis"]},
                "dof_names": content["dof_names"],
                "primitives": [
                    {"name": p.name, "duration": float(p.duration), "duration_std": float(p.duration_std),
                     "n_demos": int(p.n_demos),
                     "n_basis": p.n_basis,
                     "mean": p.mean.tolist(), "covariance": p.covariance.tolist(),
                     "timed_demos": int(timed), "weight_scatter": scatter.tolist()}
                    for p, timed, scatter in zip(self.primitives, content["timed_demos"],
                                                 content["weight_scatters"])],
            }
            for key, spreads in (("calibration_spreads", self.calibration_spreads),
                                 ("live_calibration_spreads", self.live_calibration_spreads)):
                if spreads:
                    document[key] = {method: spread.tolist() for method, spread in spreads.items()}
            document.update({key: errors.tolist()
                             for key, errors in _duration_errors_fields(self.duration_errors).items()})
            write_atomically(path, lambda stream: yaml.safe_dump(document, stream, sort_keys=False, width=120,
                                                                  encoding="utf-8"))
        return path

    @classmethod
    def load(cls, path) -> ProMPLibrary:
        """Read and validate a library file; a bad file raises :class:`LibraryFormatError`.

        Sizes are checked against the module's bounds (``MAX_*``) before the data they size is
        read: an .npz member is read only under its expected name, after its declared size and
        its .npy header (shape, dtype) passed; a .yaml file is refused if it is larger than
        ``MAX_YAML_BYTES``, uses anchors, aliases or non-standard tags, or nests deeper than
        ``MAX_YAML_DEPTH``.
        """
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix not in (".npz", ".yaml", ".yml"):
            raise LibraryFormatError(f"{path}: unknown library format {path.suffix!r} (use .npz or .yaml)")
        if not path.is_file():
            raise LibraryFormatError(f"{path}: no such file")
        try:
            layout, arrays = _read_npz(path) if suffix == ".npz" else _read_yaml(path)
            return _assemble(layout, arrays)
        except LibraryFormatError as error:
            raise LibraryFormatError(f"{path}: {_one_line(error)}") from None
        except OSError as error:
            raise LibraryFormatError(f"{path}: cannot read ({error.strerror or error})") from None


_ARRAY_FIELDS = ("durations", "duration_stds", "n_demos", "means", "covariances", "timed_demos", "weight_scatters")


def _spread_shapes(n_dofs: int) -> tuple:
    """The shapes a calibration spread may have: with its observed-phase rows, and without (one for all)."""
    return (len(SPREAD_ROW_PHASES), n_dofs, len(SPREAD_LEADS)), (n_dofs, len(SPREAD_LEADS))


def _read_spread(archive: zipfile.ZipFile, key: str, n_dofs: int) -> np.ndarray:
    """The spread member ``key`` in either of its shapes (:func:`_spread_shapes`)."""
    rows, single = _spread_shapes(n_dofs)
    try:
        return _read_member(archive, key, NPY_HEADER_BYTES + 8 * math.prod(rows), rows,
                            f"{len(SPREAD_ROW_PHASES)} rows, {n_dofs} DoFs and {len(SPREAD_LEADS)} leads"
                            ).astype(np.float64)
    except LibraryFormatError:
        return _read_member(archive, key, NPY_HEADER_BYTES + 8 * math.prod(single), single,
                            f"{n_dofs} DoFs and {len(SPREAD_LEADS)} leads").astype(np.float64)


DURATION_ERRORS_FIELD = "duration_errors"


def checked_duration_errors(value) -> np.ndarray:
    """A learned duration error (len(DURATION_ERROR_PHASES),) as float64; ValueError if its shape or values
    are wrong."""
    errors = np.array(value, dtype=float)
    if errors.shape != DURATION_ERROR_PHASES.shape:
        raise ValueError(f"duration errors have shape {errors.shape}, expected {DURATION_ERROR_PHASES.shape} "
                         f"(one per phase of DURATION_ERROR_PHASES)")
    if not np.all((errors >= 0) & (errors <= MAX_DURATION_ERROR)):
        raise ValueError(f"duration errors must be finite and in [0, {MAX_DURATION_ERROR:g}]")
    return errors


def _duration_errors_fields(errors) -> dict:
    """The file fields of a learned duration error (none without one)."""
    return {} if errors is None else {DURATION_ERRORS_FIELD: errors}


def _assembled_duration_errors(layout, arrays: dict):
    """The checked duration errors of the arrays read (None when the file has none)."""
    if DURATION_ERRORS_FIELD not in arrays:
        return None
    if layout.version < 4:
        raise LibraryFormatError(f"field '{DURATION_ERRORS_FIELD}': not a field of format version {layout.version}")
    try:
        return checked_duration_errors(arrays[DURATION_ERRORS_FIELD])
    except ValueError as error:
        raise LibraryFormatError(f"field '{DURATION_ERRORS_FIELD}': {error}") from None


def _spread_field(method: str) -> str:
    return f"calibration_spread_{method}"


def _live_spread_field(method: str) -> str:
    return f"live_calibration_spread_{method}"


def _checked_spreads(spreads: Mapping | None, n_dofs: int, label: str) -> dict:
    """The calibration spreads per method as arrays (R, D, L), a spread without rows repeated for every row;
    ValueError for an unknown method, a wrong shape or a factor outside [MIN_SPREAD, MAX_SPREAD]."""
    checked = {}
    for method, spread in (spreads or {}).items():
        spread = np.array(spread, dtype=float)
        if method not in METHODS:
            raise ValueError(f"{label} for unknown method {method!r} (known: {', '.join(METHODS)})")
        shapes = _spread_shapes(n_dofs)
        if spread.shape not in shapes:
            raise ValueError(f"{label} of {method!r} has shape {spread.shape}, expected "
                             f"{' or '.join(map(str, shapes))}")
        if not np.all((spread >= MIN_SPREAD) & (spread <= MAX_SPREAD)):
            raise ValueError(f"{label} of {method!r} must be finite and in [{MIN_SPREAD:g}, {MAX_SPREAD:g}]")
        checked[str(method)] = np.array(np.broadcast_to(spread, shapes[0]))
    return checked


#: The optional calibration spread of each method, in an .npz file and in :meth:`ProMPLibrary.to_dict`.
_SPREAD_FIELDS = {_spread_field(method): method for method in METHODS}
#: The optional live-timing calibration spread of each method (version 4 on).
_LIVE_SPREAD_FIELDS = {_live_spread_field(method): method for method in METHODS}
#: The first version with live-timing calibration spreads.
LIVE_SPREAD_VERSION = 4


def _live_spread_fields(layout: _Layout) -> dict:
    """The live-timing spread fields a file of the layout's version may have (none before version 4)."""
    return _LIVE_SPREAD_FIELDS if layout.version >= LIVE_SPREAD_VERSION else {}
#: The key of each array field in a YAML primitive.
_YAML_KEYS = {"durations": "duration", "duration_stds": "duration_std", "n_demos": "n_demos", "means": "mean",
              "covariances": "covariance", "timed_demos": "timed_demos", "weight_scatters": "weight_scatter"}


# -------------------------------------------------------------------- writing
def write_atomically(path, write) -> None:
    """Call ``write(stream)`` on a new binary temporary file beside ``path``, then rename it over ``path``.

    The temporary file gets the permissions a new file gets (or those of the file it replaces) and is flushed
    to disk before the rename. On any failure it is removed and ``path`` is untouched; an OSError is raised
    naming ``path``. An existing ``path`` that is not a regular file or folder (``/dev/stdout``, a FIFO, a
    device) is written into directly: renaming over it would replace the device or pipe with a file.
    """
    try:
        if _is_stream(path):
            with open(path, "wb") as stream:
                write(stream)
            return
        target = Path(os.path.realpath(path))
        temporary = target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp")
        descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        try:
            with open(descriptor, "wb") as stream:
                write(stream)
                stream.flush()
                os.fsync(stream.fileno())
            if target.exists():
                os.chmod(temporary, stat.S_IMODE(target.stat().st_mode))
            os.replace(temporary, target)
        except BaseException:
            temporary.unlink(missing_ok=True)
            raise
    except OSError as error:
        raise OSError(error.errno, error.strerror or str(error), str(path)) from None


def _is_stream(path) -> bool:
    """Whether ``path`` (its symbolic links followed) exists and is neither a regular file nor a folder."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


# ----------------------------------------------------------------- validation
@dataclass(frozen=True)
class _Layout:
    """The validated counts of a library file, which fix the shape of every array in it."""

    n_basis: int
    names: tuple
    dof_names: tuple
    version: int = FORMAT_VERSION

    def shapes(self) -> dict:
        """The shape of every array of the file (version 1 has no ``duration_stds``, versions 1 and 2 no
        ``timed_demos`` and ``weight_scatters``)."""
        n, d, m = len(self.names), len(self.dof_names), self.n_basis
        stds = {"duration_stds": (n,)} if self.version >= 2 else {}
        statistics = {"timed_demos": (n,), "weight_scatters": (n, d * m, d * m)} if self.version >= 3 else {}
        return {"durations": (n,), **stds, "n_demos": (n,), "means": (n, d, m), "covariances": (n, d * m, d * m),
                **statistics}

    def describe(self) -> str:
        return (f"{len(self.names)} primitives, {len(self.dof_names)} DoFs and the shared basis of "
                f"{self.n_basis} functions")


def _one_line(error) -> str:
    return " ".join(str(error).split())


def _show(value) -> str:
    """A short, one-line rendering of a value from a file, for messages."""
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        text = repr(value)
        return text if len(text) <= 60 else text[:57] + "..."
    return f"a {type(value).__name__}"


def _field(mapping: dict, key: str, label: str | None = None):
    if key not in mapping:
        raise LibraryFormatError(f"field '{label or key}': missing")
    return mapping[key]


def _integer(value, field: str, low: int | None = None, high: int | None = None) -> int:
    """An integral number (an integer, or a float with an integral value) within [low, high]."""
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value.item()
    if type(value) is float and value.is_integer():
        value = int(value)
    if type(value) is not int:
        raise LibraryFormatError(f"field '{field}': expected an integer, got {_show(value)}")
    if low is not None and not low <= value <= high:
        raise LibraryFormatError(f"field '{field}': expected an integer from {low} to {high}, got {_show(value)}")
    return value


def _names(values, field: str, limit: int, item_label: str) -> tuple:
    """A list of names: strings (or integers, from YAML) of printable characters."""
    if isinstance(values, np.ndarray):
        values = values.tolist()
    if not isinstance(values, list):
        raise LibraryFormatError(f"field '{field}': expected a list of names, got {_show(values)}")
    if len(values) > limit:
        raise LibraryFormatError(f"field '{field}': {len(values)} names, more than the limit of {limit}")
    names = []
    for i, name in enumerate(values):
        if type(name) is int:
            name = str(name)
        if not isinstance(name, str):
            raise LibraryFormatError(f"field '{item_label.format(i)}': expected a name (a string), "
                                     f"got {_show(name)}")
        if len(name) > MAX_NAME_LENGTH or not name.isprintable():
            raise LibraryFormatError(f"field '{item_label.format(i)}': a name must be at most {MAX_NAME_LENGTH} "
                                     f"printable characters, got {_show(name)}")
        names.append(name)
    return tuple(names)


def _layout(fmt, version, n_basis, names, dof_names, name_label: str = "names[{}]") -> _Layout:
    """Validate the header fields of a library file and the sizes they imply, before any array is read."""
    if fmt is not None:
        if isinstance(fmt, np.ndarray) and fmt.shape == ():
            fmt = fmt.item()
        if fmt != FORMAT_NAME:
            raise LibraryFormatError(f"field 'format': expected {FORMAT_NAME!r}, got {_show(fmt)}")
    version = _integer(version, "format_version")
    if version not in READABLE_VERSIONS:
        raise LibraryFormatError(f"field 'format_version': version {version} is not supported "
                                 f"(this reader knows {', '.join(map(str, READABLE_VERSIONS))})")
    names = _names(names, "names", MAX_PRIMITIVES, name_label)
    dof_names = _names(dof_names, "dof_names", MAX_DOFS, "dof_names[{}]")
    if not names:
        raise LibraryFormatError("field 'names': no primitives")
    if not dof_names:
        raise LibraryFormatError("field 'dof_names': no DoFs")
    for field, values in (("names", names), ("dof_names", dof_names)):
        repeated = sorted(name for name, count in Counter(values).items() if count > 1)
        if repeated:
            raise LibraryFormatError(f"field '{field}': names are not unique, repeated: {repeated[:5]}")
    n_basis = _integer(n_basis, "n_basis", 2, MAX_N_BASIS)
    weights = len(dof_names) * n_basis
    if weights > MAX_WEIGHTS:
        raise LibraryFormatError(f"field 'n_basis': {len(dof_names)} DoFs x {n_basis} basis functions = "
                                 f"{weights} weights per primitive, more than the limit of {MAX_WEIGHTS}")
    squares = 2 if version >= 3 else 1                  # version 3: the covariance and the weight scatter
    array_bytes = 8 * len(names) * (squares * weights * weights + weights + 4)
    if array_bytes > MAX_ARRAY_BYTES:
        raise LibraryFormatError(f"field 'covariances': {len(names)} primitives of {weights} x {weights} "
                                 f"need {array_bytes / 2**20:.0f} MiB, more than the limit of "
                                 f"{MAX_ARRAY_BYTES // 2**20} MiB")
    return _Layout(n_basis, names, dof_names, version)


def _first(mask) -> int:
    return int(np.flatnonzero(mask)[0])


def _assemble(layout: _Layout, arrays: dict) -> ProMPLibrary:
    """Check the arrays (float64) against the layout and the value bounds; build the library."""
    names = layout.names
    for key, shape in layout.shapes().items():
        value = arrays[key]
        if value.shape != shape:
            raise LibraryFormatError(f"field '{key}': shape {value.shape}, expected {shape} for "
                                     f"{layout.describe()}")
        if not np.all(np.isfinite(value)):
            raise LibraryFormatError(f"field '{key}': contains NaN or Inf")
    durations = arrays["durations"]
    wrong = (durations < MIN_DURATION) | (durations > MAX_DURATION)
    if np.any(wrong):
        i = _first(wrong)
        raise LibraryFormatError(f"field 'durations': primitive {i} ({names[i]}) lasts {durations[i]:g} s, "
                                 f"every duration must be from {MIN_DURATION:g} to {MAX_DURATION:g} s")
    stds = arrays.get("duration_stds", np.zeros(len(names)))    # version 1: no duration spread
    wrong = (stds < 0) | (stds > MAX_DURATION)
    if np.any(wrong):
        i = _first(wrong)
        raise LibraryFormatError(f"field 'duration_stds': primitive {i} ({names[i]}) has {stds[i]:g} s, "
                                 f"every duration standard deviation must be from 0 to {MAX_DURATION:g} s")
    n_demos = arrays["n_demos"]
    wrong = (n_demos != np.round(n_demos)) | (n_demos < 1) | (n_demos > MAX_DEMOS)
    if np.any(wrong):
        i = _first(wrong)
        raise LibraryFormatError(f"field 'n_demos': primitive {i} ({names[i]}) has {n_demos[i]:g} demos, "
                                 f"expected an integer from 1 to {MAX_DEMOS}")
    for key in ("means", "covariances"):
        largest = float(np.max(np.abs(arrays[key])))
        if largest > MAX_MAGNITUDE:
            raise LibraryFormatError(f"field '{key}': a value of magnitude {largest:.3g}, more than the "
                                     f"limit of {MAX_MAGNITUDE:g}")
    timed, scatters = _check_statistics(layout, arrays)
    primitives = []
    for i, name in enumerate(names):
        covariance = arrays["covariances"][i]
        if not np.allclose(covariance, covariance.T, rtol=SYMMETRY_RTOL, atol=SYMMETRY_ATOL):
            raise LibraryFormatError(f"field 'covariances[{i}]' ({name}): not symmetric")
        try:
            np.linalg.cholesky(covariance)
        except np.linalg.LinAlgError:
            raise LibraryFormatError(f"field 'covariances[{i}]' ({name}): not positive definite") from None
        primitives.append(ProMP(name=name, mean=arrays["means"][i], covariance=covariance,
                                dof_names=layout.dof_names, duration=float(durations[i]),
                                n_demos=int(n_demos[i]), duration_std=float(stds[i]),
                                weight_scatter=scatters[i], timed_demos=timed[i]))
    return ProMPLibrary(primitives, RBFBasis(layout.n_basis),
                        calibration_spreads=_assembled_spreads(layout, arrays, _SPREAD_FIELDS),
                        live_calibration_spreads=_assembled_spreads(layout, arrays, _LIVE_SPREAD_FIELDS),
                        duration_errors=_assembled_duration_errors(layout, arrays))


def _assembled_spreads(layout: _Layout, arrays: dict, spread_fields: dict) -> dict:
    """The spreads of ``spread_fields`` (field -> method) among ``arrays``, each checked."""
    spreads = {}
    for key, method in spread_fields.items():
        if key not in arrays:
            continue
        spread, shapes = arrays[key], _spread_shapes(len(layout.dof_names))
        if spread.shape not in shapes:
            raise LibraryFormatError(f"field '{key}': shape {spread.shape}, expected {' or '.join(map(str, shapes))} "
                                     f"for {len(SPREAD_ROW_PHASES)} observed-phase rows, "
                                     f"{len(layout.dof_names)} DoFs and {len(SPREAD_LEADS)} leads")
        if not np.all((spread >= MIN_SPREAD) & (spread <= MAX_SPREAD)):
            raise LibraryFormatError(f"field '{key}': every factor must be finite and in "
                                     f"[{MIN_SPREAD:g}, {MAX_SPREAD:g}]")
        spreads[method] = spread
    return spreads


def _check_statistics(layout: _Layout, arrays: dict) -> tuple[list, list]:
    """The demonstration statistics of a version 3 file, checked (None for each primitive of an older one)."""
    names, n_demos = layout.names, arrays["n_demos"]
    if layout.version < 3:
        return [None] * len(names), [None] * len(names)
    timed = arrays["timed_demos"]
    wrong = (timed != np.round(timed)) | (timed < 0) | (timed > n_demos)
    if np.any(wrong):
        i = _first(wrong)
        raise LibraryFormatError(f"field 'timed_demos': primitive {i} ({names[i]}) has {timed[i]:g} timed demos, "
                                 f"expected an integer from 0 to its n_demos ({n_demos[i]:g})")
    scatters = arrays["weight_scatters"]
    largest = np.max(np.abs(scatters.reshape(len(names), -1)), axis=1)
    wrong = largest > MAX_MAGNITUDE * n_demos
    if np.any(wrong):
        i = _first(wrong)
        raise LibraryFormatError(f"field 'weight_scatters': primitive {i} ({names[i]}) has a value of magnitude "
                                 f"{largest[i]:.3g}, more than the limit of {MAX_MAGNITUDE:g} times its n_demos")
    for i, name in enumerate(names):
        scatter = scatters[i]
        if not np.allclose(scatter, scatter.T, rtol=SYMMETRY_RTOL, atol=SYMMETRY_ATOL * max(n_demos[i], 1.0)):
            raise LibraryFormatError(f"field 'weight_scatters[{i}]' ({name}): not symmetric")
        shift = SCATTER_PSD_TOLERANCE * max(float(np.max(np.diag(scatter))), 0.0) + 1e-300
        try:
            np.linalg.cholesky(scatter + shift * np.eye(len(scatter)))
        except np.linalg.LinAlgError:
            raise LibraryFormatError(f"field 'weight_scatters[{i}]' ({name}): not positive "
                                     "semi-definite") from None
    return [int(t) for t in timed], list(scatters)


# ------------------------------------------------------------------------ npz
_ZIP_END = struct.Struct("<4s4H2LH")
_ZIP_END_SIGNATURE = b"PK\x05\x06"
_ZIP64_LOCATOR = struct.Struct("<4sLQL")
_ZIP64_LOCATOR_SIGNATURE = b"PK\x06\x07"
_NPY_MAGIC = b"\x93NUMPY"

#: The dtype kinds each .npz member may have: text, real floating, or integral (integer or real).
_NPZ_KINDS = {"format": "U", "format_version": "iuf", "n_basis": "iuf", "names": "U", "dof_names": "U",
              "durations": "f", "duration_stds": "f", "n_demos": "iuf", "means": "f", "covariances": "f",
              "timed_demos": "iuf", "weight_scatters": "f",
              **{key: "f" for key in (*_SPREAD_FIELDS, *_LIVE_SPREAD_FIELDS)}, DURATION_ERRORS_FIELD: "f"}
_KIND_NAMES = {"U": "text", "f": "a real floating dtype", "iuf": "an integer or real floating dtype"}

#: What a damaged zip member or .npy header raises while it is read (numpy's header parser
#: tokenizes a header it cannot evaluate, hence TokenError).
_MEMBER_ERRORS = (OSError, ValueError, EOFError, RuntimeError, NotImplementedError, RecursionError,
                  tokenize.TokenError, zipfile.BadZipFile, zlib.error)


def _check_zip_directory(path: Path) -> None:
    """Refuse a plain .npy, and a zip whose directory is larger than a library needs, before zipfile reads it."""
    with open(path, "rb") as stream:
        if stream.read(len(_NPY_MAGIC)) == _NPY_MAGIC:
            raise LibraryFormatError("not a readable .npz file: it is a single .npy array, not a zip of "
                                     "the library's named arrays")
        size = stream.seek(0, os.SEEK_END)
        tail_size = min(size, _ZIP64_LOCATOR.size + _ZIP_END.size + 0xFFFF)
        stream.seek(size - tail_size)
        tail = stream.read(tail_size)
    # The end record is the last signature that leaves room for the record (the zip comment follows it).
    at = tail.rfind(_ZIP_END_SIGNATURE, 0, len(tail) - _ZIP_END.size + len(_ZIP_END_SIGNATURE))
    if at < 0:
        raise LibraryFormatError("not a readable .npz file (no zip end record)")
    _, _, _, _, entries, directory_bytes, _, _ = _ZIP_END.unpack_from(tail, at)
    if tail[max(at - _ZIP64_LOCATOR.size, 0):at].startswith(_ZIP64_LOCATOR_SIGNATURE):
        raise LibraryFormatError("not a readable .npz file: zip64 archives are not supported "
                                 f"(a library is at most {MAX_ARRAY_BYTES // 2**20} MiB)")
    if entries > MAX_NPZ_MEMBERS or directory_bytes > MAX_NPZ_DIRECTORY_BYTES:
        raise LibraryFormatError(f"not a readable .npz file: its zip directory declares {entries} members in "
                                 f"{directory_bytes} bytes, more than the limit of {MAX_NPZ_MEMBERS} members in "
                                 f"{MAX_NPZ_DIRECTORY_BYTES} bytes")


def _read_npz(path: Path) -> tuple[_Layout, dict]:
    _check_zip_directory(path)
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, ValueError, EOFError, NotImplementedError) as error:
        raise LibraryFormatError(f"not a readable .npz file ({_one_line(error)})") from None
    with archive:
        header = {key: _read_member(archive, key, MAX_NPZ_SMALL_MEMBER_BYTES)
                  for key in ("format_version", "n_basis", "names", "dof_names")}
        fmt = (_read_member(archive, "format", MAX_NPZ_SMALL_MEMBER_BYTES)
               if "format.npy" in archive.namelist() else None)
        layout = _layout(fmt, header["format_version"], header["n_basis"], header["names"], header["dof_names"])
        arrays = {key: _read_member(archive, key, NPY_HEADER_BYTES + 8 * math.prod(shape), shape, layout.describe())
                  .astype(np.float64) for key, shape in layout.shapes().items()}
        for key in (*_SPREAD_FIELDS, *_live_spread_fields(layout)):
            if f"{key}.npy" in archive.namelist():
                arrays[key] = _read_spread(archive, key, len(layout.dof_names))
        if f"{DURATION_ERRORS_FIELD}.npy" in archive.namelist():
            arrays[DURATION_ERRORS_FIELD] = _read_member(
                archive, DURATION_ERRORS_FIELD, NPY_HEADER_BYTES + 8 * DURATION_ERROR_PHASES.size,
                DURATION_ERROR_PHASES.shape, f"{DURATION_ERROR_PHASES.size} phases").astype(np.float64)
    return layout, arrays


def _read_member(archive: zipfile.ZipFile, key: str, max_bytes: int, shape: tuple | None = None,
                 layout: str = "") -> np.ndarray:
    """The array ``<key>.npy`` of the archive, its size, header, dtype and shape checked before its data is read.

    Without ``shape``, the member must be a scalar, or a list of names (``names``, ``dof_names``);
    ``layout`` describes where ``shape`` comes from, for the message.
    """
    try:
        info = archive.getinfo(f"{key}.npy")
    except KeyError:
        raise LibraryFormatError(f"field '{key}': missing") from None
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise LibraryFormatError(f"field '{key}': zip compression method {info.compress_type} is not supported "
                                 "(numpy.savez and savez_compressed write 0 and 8)")
    if info.file_size > max_bytes:
        raise LibraryFormatError(f"field '{key}': {info.file_size} bytes uncompressed, more than the "
                                 f"{max_bytes} bytes this field can need")
    try:
        with archive.open(info) as stream:
            version = npy_format.read_magic(stream)
            if version == (1, 0):
                member_shape, fortran_order, dtype = npy_format.read_array_header_1_0(stream)
            elif version == (2, 0):
                member_shape, fortran_order, dtype = npy_format.read_array_header_2_0(stream)
            else:
                raise LibraryFormatError(f"field '{key}': .npy format version {version} is not supported")
            _check_member_header(key, member_shape, dtype, shape, layout)
            count = math.prod(member_shape)
            data = stream.read(count * dtype.itemsize)
    except LibraryFormatError:
        raise
    except _MEMBER_ERRORS as error:
        raise LibraryFormatError(f"field '{key}': not a readable .npy member ({_one_line(error)[:200]})") from None
    if len(data) != count * dtype.itemsize:
        raise LibraryFormatError(f"field '{key}': the data ends after {len(data)} of "
                                 f"{count * dtype.itemsize} bytes")
    if dtype.kind == "U" and count and np.max(np.frombuffer(data, dtype=dtype.str[0] + "u4")) > 0x10FFFF:
        raise LibraryFormatError(f"field '{key}': not valid text (a character beyond U+10FFFF)")
    array = np.frombuffer(data, dtype=dtype, count=count) if count else np.empty(0, dtype=dtype)
    return array.reshape(member_shape, order="F" if fortran_order else "C")


def _check_member_header(key: str, member_shape: tuple, dtype: np.dtype, shape: tuple | None, layout: str) -> None:
    if dtype.hasobject:
        raise LibraryFormatError(f"field '{key}': not a readable .npz file member: dtype object "
                                 "(pickled data is never loaded)")
    kinds = _NPZ_KINDS[key]
    itemsize_limit = 4 * MAX_NAME_LENGTH if kinds == "U" else 8
    if (dtype.kind not in kinds or dtype.fields is not None or dtype.subdtype is not None
            or dtype.itemsize > itemsize_limit):
        raise LibraryFormatError(f"field '{key}': dtype {dtype}, expected {_KIND_NAMES[kinds]}"
                                 + (f" of at most {MAX_NAME_LENGTH} characters" if kinds == "U" else ""))
    if shape is not None:
        if member_shape != shape:
            raise LibraryFormatError(f"field '{key}': shape {member_shape}, expected {shape} for {layout}")
    elif key in ("names", "dof_names"):
        limit = MAX_PRIMITIVES if key == "names" else MAX_DOFS
        if len(member_shape) != 1 or member_shape[0] > limit:
            raise LibraryFormatError(f"field '{key}': shape {member_shape}, expected a list of at most "
                                     f"{limit} names")
    elif member_shape != ():
        raise LibraryFormatError(f"field '{key}': shape {member_shape}, expected a single value")


# ----------------------------------------------------------------------- yaml
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
#: Tags a library file may spell out; any other (``!!python/...``, ``!!binary``, ``!!set``, ...) is refused.
_YAML_TAGS = {"!"} | {f"tag:yaml.org,2002:{name}" for name in ("str", "int", "float", "bool", "null", "seq", "map")}


class _YamlFrame:
    """An open YAML list or mapping while the events of a file are checked."""

    def __init__(self, path: str, is_mapping: bool):
        self.path, self.is_mapping = path, is_mapping
        self.index, self.key, self.awaiting_key = 0, None, True

    def child_path(self) -> str:
        if not self.is_mapping:
            return f"{self.path}[{self.index}]"
        if self.awaiting_key:
            return self.path
        key = self.key if self.key.isprintable() and len(self.key) <= 60 else repr(self.key[:60])
        return key if self.path == "<root>" else f"{self.path}.{key}"

    def child_done(self) -> None:
        if self.is_mapping:
            self.awaiting_key = True
        else:
            self.index += 1


def _check_yaml_events(text: str) -> None:
    """Refuse anchors, aliases, non-standard tags, complex keys, deep nesting and too many or too long
    values, before anything is built."""
    frames: list[_YamlFrame] = []
    for count, event in enumerate(yaml.parse(text, Loader=_YAML_LOADER)):
        if isinstance(event, yaml.CollectionEndEvent):
            frames.pop()
            if frames:
                frames[-1].child_done()
            continue
        if not isinstance(event, yaml.NodeEvent):
            continue
        parent = frames[-1] if frames else None
        path = parent.child_path() if parent else "<root>"
        if count > MAX_YAML_NODES:
            raise LibraryFormatError(f"field '{path}': more than {MAX_YAML_NODES} values in the file")
        is_key = parent is not None and parent.is_mapping and parent.awaiting_key
        if isinstance(event, yaml.AliasEvent) or event.anchor is not None:
            raise LibraryFormatError(f"field '{path}': YAML anchors and aliases are not allowed")
        if event.tag is not None and event.tag not in _YAML_TAGS:
            raise LibraryFormatError(f"field '{path}': YAML tag {_show(event.tag)} is not allowed")
        if isinstance(event, yaml.ScalarEvent):
            if len(event.value) > MAX_YAML_SCALAR_LENGTH:
                raise LibraryFormatError(f"field '{path}': a value of {len(event.value)} characters, more than "
                                         f"the limit of {MAX_YAML_SCALAR_LENGTH}")
            if is_key:
                parent.key, parent.awaiting_key = event.value, False
            elif parent:
                parent.child_done()
            continue
        if is_key:
            raise LibraryFormatError(f"field '{path}': a mapping key must be a plain value")
        if len(frames) >= MAX_YAML_DEPTH:
            raise LibraryFormatError(f"field '{path}': nested deeper than {MAX_YAML_DEPTH} levels")
        frames.append(_YamlFrame(path, isinstance(event, yaml.MappingStartEvent)))


def _parse_yaml(path: Path):
    with open(path, "rb") as stream:
        data = stream.read(MAX_YAML_BYTES + 1)
    if len(data) > MAX_YAML_BYTES:
        raise LibraryFormatError(f"not a readable YAML file: larger than the limit of "
                                 f"{MAX_YAML_BYTES // 2**20} MiB (use .npz for large libraries)")
    try:
        text = data.decode("utf-8")
        _check_yaml_events(text)
        return yaml.load(text, Loader=_YAML_LOADER)
    except (UnicodeDecodeError, yaml.YAMLError, ValueError, TypeError) as error:
        if isinstance(error, LibraryFormatError):
            raise
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) if isinstance(error, yaml.YAMLError) else error
        detail = f": {_one_line(problem)[:200]}" if problem else ""
        raise LibraryFormatError(f"not a readable YAML file ({type(error).__name__}{where}{detail})") from None


def _is_number(value) -> bool:
    return type(value) is int or type(value) is float


def _numbers(value, label: str) -> np.ndarray:
    """A float64 array from a YAML number or rectangular nested list of numbers (no bools, strings, dates)."""
    try:
        if _is_number(value):
            return np.array(float(value))
        if not isinstance(value, list):
            raise LibraryFormatError(f"field '{label}': expected numbers, got {_show(value)}")
        if all(map(_is_number, value)):
            return np.array(value, dtype=np.float64)
    except OverflowError:
        raise LibraryFormatError(f"field '{label}': a number too large for a float") from None
    rows = [_numbers(item, label) for item in value]
    if len({row.shape for row in rows}) > 1:
        raise LibraryFormatError(f"field '{label}': not a rectangular array (rows of different shapes)")
    return np.stack(rows)


def _read_yaml(path: Path) -> tuple[_Layout, dict]:
    document = _parse_yaml(path)
    if not isinstance(document, dict):
        raise LibraryFormatError("field '<root>': expected a mapping")
    primitives = _field(document, "primitives")
    if not isinstance(primitives, list) or not primitives:
        raise LibraryFormatError("field 'primitives': expected a non-empty list")
    if len(primitives) > MAX_PRIMITIVES:
        raise LibraryFormatError(f"field 'primitives': {len(primitives)} primitives, more than the limit of "
                                 f"{MAX_PRIMITIVES}")
    basis = _field(document, "basis")
    if not isinstance(basis, dict):
        raise LibraryFormatError("field 'basis': expected a mapping")
    if basis.get("type", "normalized_gaussian_rbf") != "normalized_gaussian_rbf":
        raise LibraryFormatError(f"field 'basis.type': unsupported basis {_show(basis.get('type'))}")
    n_basis = _field(basis, "n_basis", "basis.n_basis")
    for i, entry in enumerate(primitives):
        if not isinstance(entry, dict):
            raise LibraryFormatError(f"field 'primitives[{i}]': expected a mapping")
        for key in ("name", "duration", "n_demos", "mean", "covariance"):
            _field(entry, key, f"primitives[{i}].{key}")
        if entry.get("n_basis", n_basis) != n_basis:
            raise LibraryFormatError(f"field 'primitives[{i}].n_basis': {_show(entry.get('n_basis'))} differs "
                                     f"from the shared basis.n_basis {_show(n_basis)}")
    layout = _layout(document.get("format"), _field(document, "format_version"), n_basis,
                     [entry["name"] for entry in primitives], _field(document, "dof_names"),
                     name_label="primitives[{}].name")
    arrays = {}
    for field, shape in layout.shapes().items():
        key, expected = _YAML_KEYS[field], shape[1:]
        values = []
        for i, entry in enumerate(primitives):
            value = _numbers(_field(entry, key, f"primitives[{i}].{key}"), f"primitives[{i}].{key}")
            if value.shape != expected:
                raise LibraryFormatError(f"field 'primitives[*].{key}': primitives[{i}] ({layout.names[i]}) has "
                                         f"shape {value.shape}, every primitive needs {expected} for "
                                         f"{layout.describe()}")
            values.append(value)
        arrays[field] = np.stack(values)
    _yaml_spreads(document, "calibration_spreads", _spread_field, arrays)
    if _live_spread_fields(layout):
        _yaml_spreads(document, "live_calibration_spreads", _live_spread_field, arrays)
    if DURATION_ERRORS_FIELD in document:
        arrays[DURATION_ERRORS_FIELD] = _numbers(document[DURATION_ERRORS_FIELD], DURATION_ERRORS_FIELD)
    return layout, arrays


def _yaml_spreads(document: dict, key: str, field, arrays: dict) -> None:
    """The YAML mapping ``key`` of method to spread, into ``arrays`` under ``field(method)``."""
    spreads = document.get(key, {})
    if not isinstance(spreads, dict):
        raise LibraryFormatError(f"field '{key}': expected a mapping of method to spread")
    for method, value in spreads.items():
        if method not in METHODS:
            raise LibraryFormatError(f"field '{key}': unknown method {_show(method)} "
                                     f"(known: {', '.join(METHODS)})")
        arrays[field(method)] = _numbers(value, f"{key}.{method}")
