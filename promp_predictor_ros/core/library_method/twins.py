"""How each step of the library method gets its compiled twin.

Every step is written twice in the module of its equations: ``name`` in
numpy, and ``name_compiled`` in explicit loops under :func:`compiled_twin`,
which is ``numba.njit(cache=True, nogil=True)`` allowed to reassociate sums
and contract products into fused multiply-adds (``fastmath`` "reassoc" and
"contract" only: NaN and Inf keep their meaning, so the finiteness checks
hold), which lets the compiler vectorize the dot products of the loops. The
twins then agree with numpy to rounding, not bit for bit. Without numba the
compiled twins stay plain Python functions and only the numpy kernel is offered.

numba's disk cache checks only the source file of the function it caches,
while the compiled update calls twins from every module of this package. The
cache locators registered here stamp each cached twin with the contents of
all of the package's modules, so that changing any step recompiles them all.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

try:
    import numba
    from numba.core import caching
except ImportError as error:
    numba = None
    NUMBA_IMPORT_ERROR = str(error)
else:
    NUMBA_IMPORT_ERROR = None

PACKAGE_DIRECTORY = Path(__file__).resolve().parent


def package_sources_stamp() -> bytes:
    """SHA-256 over the name and contents of every module of this package."""
    digest = hashlib.sha256()
    for path in sorted(PACKAGE_DIRECTORY.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.digest()


if numba is not None:

    class _PackageSourcesStamp:
        """A cache locator's source stamp over the whole package, for this package's functions only."""

        def get_source_stamp(self):
            return package_sources_stamp()

        @classmethod
        def from_function(cls, py_func, py_file):
            if Path(py_file).resolve().parent != PACKAGE_DIRECTORY:
                return None
            return super().from_function(py_func, py_file)

    class PackageInTreeCacheLocator(_PackageSourcesStamp, caching.InTreeCacheLocator):
        """Beside the sources (``__pycache__``), as numba's default."""

    class PackageUserWideCacheLocator(_PackageSourcesStamp, caching.UserWideCacheLocator):
        """In the user's cache directory, where the installed sources are read-only."""

    # Ahead of numba's own in-tree locator; a NUMBA_CACHE_DIR set by the user still comes first.
    _locators = caching.CacheImpl._locator_classes
    if PackageInTreeCacheLocator not in _locators:
        _locators[_locators.index(caching.InTreeCacheLocator):0] = [PackageInTreeCacheLocator,
                                                                   PackageUserWideCacheLocator]


def compiled_twin(function):
    """``function`` compiled by numba (cached on disk, releasing the GIL, sums reassociable); unchanged without
    numba."""
    if numba is None:
        return function
    return numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})(function)
