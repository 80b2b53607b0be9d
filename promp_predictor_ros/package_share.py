"""The installed package's share directory and the node's rule for finding a file in it, without rclpy.

colcon installs ``config/`` and ``launch/`` under ``share/promp_predictor_ros`` (``setup.py``'s
``data_files``); a pip install has no share directory, so paths stay as given.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE = "promp_predictor_ros"


def share_directory() -> Path | None:
    """The package's share directory where the ament index knows the package (a colcon install), else None
    (also when ``AMENT_PREFIX_PATH`` is unset: nothing is sourced)."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        return None
    try:
        return Path(get_package_share_directory(PACKAGE))
    except (PackageNotFoundError, ValueError, OSError):
        return None


def resolve_library_path(path) -> Path:
    """``path`` as given when it exists or is absolute, else inside the share directory when it is there."""
    candidate = Path(path).expanduser()
    if candidate.is_absolute() or candidate.exists():
        return candidate
    share = share_directory()
    return share / candidate if share is not None and (share / candidate).exists() else candidate
