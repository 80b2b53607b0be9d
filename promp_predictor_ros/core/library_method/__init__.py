"""The library method's update (Oikonomou et al. 2024, Eqs. 5-15), one module per equation group.

Each step module holds a step's numpy code and its numba twin side by side,
with one signature over the records of :mod:`.model`. Every primitive has its
own phase of the sample (``phases``, (N,)) and its own RLS state, so that it
is fitted and weighed at its own time scaling; the known-phase mode gives all
the same phase:

============================ ==================================== ===============
module                       step                                  equations
============================ ==================================== ===============
:mod:`.basis_row`            ``basis_row``                         Psi(t_k)
:mod:`.rls`                  ``rls_update``                        5
:mod:`.approach`             ``approach_coefficients``             6-7
:mod:`.fit`                  ``fit_scale_shift``                   8
:mod:`.contributions`        ``primitive_contributions``           9-12
:mod:`.conditioning`         ``align_in_time``                     13 (the blend in time)
:mod:`.conditioning`         ``blend_and_condition``               13-15
:mod:`.horizon`              ``horizon``                           the horizon
============================ ==================================== ===============

:mod:`.update` composes them; :mod:`.kernels` is the table of kernels.
"""

from .kernels import KERNEL_VARIABLE, KERNELS, Kernel, LibraryKernel, resolve_kernel
from .model import LibraryArrays, LibraryModel, LibraryOutput, LibrarySettings, LibraryState

__all__ = ["KERNEL_VARIABLE", "KERNELS", "Kernel", "LibraryKernel", "resolve_kernel", "LibraryArrays",
           "LibraryModel", "LibraryOutput", "LibrarySettings", "LibraryState"]
