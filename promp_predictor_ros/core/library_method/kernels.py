"""The table of kernels of the library method: every step, and the whole update, per kernel.

``KERNELS[Kernel.NUMPY]`` holds the numpy steps, ``KERNELS[Kernel.COMPILED]``
their numba twins (present when numba imports); both have the fields of
:class:`LibraryKernel` with the same signatures, so a caller picks a kernel
once and never asks which it has.
"""

from __future__ import annotations

import os
from collections import namedtuple
from enum import StrEnum

from . import approach, basis_row, conditioning, contributions, fit, horizon, rls, update
from .twins import NUMBA_IMPORT_ERROR, compiled_twin
from .update import STEP_NAMES, bound_to


class Kernel(StrEnum):
    """How the library method's update runs; AUTO is COMPILED when numba imports, else NUMPY."""

    AUTO = "auto"
    COMPILED = "compiled"
    NUMPY = "numpy"


#: The environment variable that sets the default kernel.
KERNEL_VARIABLE = "PROMP_PREDICTOR_KERNEL"

LibraryKernel = namedtuple("LibraryKernel", STEP_NAMES + ("library_update", "update_from_fields"))

#: The module of each step, in the order of STEP_NAMES.
STEP_MODULES = dict(zip(STEP_NAMES, (basis_row, rls, approach, fit, contributions, conditioning, conditioning,
                                       horizon)))


def _numpy_kernel() -> LibraryKernel:
    steps = {name: getattr(module, name) for name, module in STEP_MODULES.items()}
    return LibraryKernel(**steps, library_update=update.library_update,
                         update_from_fields=update.update_from_fields)


def _compiled_kernel() -> LibraryKernel:
    steps = {name: getattr(module, f"{name}_compiled") for name, module in STEP_MODULES.items()}
    library_update = compiled_twin(bound_to(update.library_update, "library_update_compiled", **steps))
    update_from_fields = compiled_twin(bound_to(update.update_from_fields, "update_from_fields_compiled",
                                                library_update=library_update))
    return LibraryKernel(**steps, library_update=library_update, update_from_fields=update_from_fields)


KERNELS = {Kernel.NUMPY: _numpy_kernel()}
if NUMBA_IMPORT_ERROR is None:
    KERNELS[Kernel.COMPILED] = _compiled_kernel()


def resolve_kernel(kernel: str | None = None) -> Kernel:
    """The kernel ``kernel`` (None: ``$PROMP_PREDICTOR_KERNEL``, else "auto") stands for: COMPILED or NUMPY."""
    source = "kernel"
    if kernel is None:
        kernel, source = os.environ.get(KERNEL_VARIABLE, Kernel.AUTO), KERNEL_VARIABLE
    if kernel not in tuple(Kernel):
        raise ValueError(f"{source} must be one of {', '.join(Kernel)}, got {kernel!r}")
    kernel = Kernel(kernel)
    if kernel == Kernel.AUTO:
        return Kernel.COMPILED if Kernel.COMPILED in KERNELS else Kernel.NUMPY
    if kernel not in KERNELS:
        raise ValueError(f"{source}=compiled needs numba, which does not import: {NUMBA_IMPORT_ERROR}")
    return kernel
