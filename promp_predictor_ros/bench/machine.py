"""What the numbers depend on: the CPU, its cores and load, Python, numpy and the BLAS threads."""

from __future__ import annotations

import os
import platform
import subprocess

import numpy as np


def blas_info() -> list:
    """The BLAS/LAPACK libraries and thread counts threadpoolctl sees."""
    from threadpoolctl import threadpool_info

    keys = ("user_api", "internal_api", "version", "num_threads", "threading_layer", "architecture")
    return [{key: info.get(key) for key in keys} for info in threadpool_info()]


def cpu_model() -> str:
    """The CPU model name (as ``lscpu`` shows it)."""
    try:
        output = subprocess.run(["lscpu"], capture_output=True, text=True, check=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return platform.processor() or "unknown"
    for line in output.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def machine_info() -> dict:
    """What the numbers depend on: CPU, cores, load, Python, numpy and BLAS."""
    return {
        "cpu": cpu_model(), "cores": os.cpu_count(), "usable_cores": len(os.sched_getaffinity(0)),
        "load_average_at_start": list(os.getloadavg()), "python": platform.python_version(),
        "numpy": np.__version__, "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
        "blas": blas_info(),
    }
