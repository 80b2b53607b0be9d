"""What the ``promp-predictor`` subcommands share: the one-line usage error and its parser, the one-line
warning, the readers of a parameter file and of observed fractions, the check of an ``.npz`` input, and the
import of a command's module with optional dependencies.

Every subcommand module imports from here, never from :mod:`promp_predictor_ros.cli`, which only builds
the parser and dispatches.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import zipfile
from pathlib import Path

import yaml

from .core import PARAMETERS
from .core.library import write_atomically

#: What a missing dependency's message tells the user to do.
INSTALL_HINT = "pip install -r requirements.txt"


class UsageError(Exception):
    """An error in what the user asked for; printed as one line, exit status 2."""


def warn(message: str) -> None:
    """One line on stderr about something that worked but may not be what the user wants."""
    print(f"promp-predictor: warning: {message}", file=sys.stderr)


def check_npz_archive(path) -> None:
    """A UsageError when ``path`` is an existing file named ``.npz`` that is not a zip archive.

    numpy would read it as a pickle and, refusing to unpickle, say the file "contains pickled data".
    """
    path = Path(path)
    if path.suffix.lower() == ".npz" and path.is_file() and not zipfile.is_zipfile(path):
        raise UsageError(f"{path}: not a readable .npz file (not a zip archive of .npy arrays, as numpy.savez "
                         "writes)")


class OneLineErrorParser(argparse.ArgumentParser):
    """An argument parser whose errors are a :class:`UsageError` (one line, no usage dump)."""

    def error(self, message):
        raise UsageError(message)


def parse_fractions(text: str) -> list:
    """``--fractions``: comma-separated observed fractions, each in (0, 1)."""
    try:
        fractions = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise UsageError(f"--fractions: expected comma-separated numbers, got {text!r}") from None
    if not fractions or any(not 0.0 < f < 1.0 for f in fractions):
        raise UsageError(f"--fractions: every fraction must be in (0, 1), got {text!r}")
    return fractions


def load_params_file(path, predictor_only: bool = False) -> dict:
    """Parameters from a YAML mapping, or from the ``ros__parameters`` of a ROS params file.

    With ``predictor_only``, the node's own parameters of a ROS params file (``library_path``,
    ``start_mode``, ...) are left out, so ``config/predictor.yaml`` serves the offline tools too;
    in a plain mapping every name must be a predictor parameter.
    """
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as stream:
            document = yaml.safe_load(stream) or {}
    except OSError as error:
        raise UsageError(f"--params: cannot read {path} ({error.strerror})") from None
    except (yaml.YAMLError, UnicodeDecodeError):
        raise UsageError(f"--params: {path} is not valid YAML") from None
    if isinstance(document, dict) and len(document) == 1:
        (only,) = document.values()
        if isinstance(only, dict) and "ros__parameters" in only:
            document = only["ros__parameters"]
            if predictor_only and isinstance(document, dict):
                names = {spec.name for specs in PARAMETERS.values() for spec in specs}
                document = {name: value for name, value in document.items() if name in names}
    if not isinstance(document, dict):
        raise UsageError(f"--params: {path} must hold a mapping of parameter names to values")
    return document


def import_command_module(name: str, needed_by: str = "this command"):
    """The module ``name`` of this package; an ImportError becomes a UsageError naming the missing package.

    ``needed_by`` names what needs the module in the message, e.g. ``"replay --live"``.
    """
    try:
        return importlib.import_module(f".{name}", __package__)
    except ImportError as error:
        raise UsageError(f"{needed_by} needs {error.name or error}, which is not installed here "
                         f"({INSTALL_HINT})") from None


def write_text_atomically(path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`~.core.library.write_atomically`)."""
    write_atomically(path, lambda stream: stream.write(text.encode("utf-8")))


def save_figure_atomically(figure, path, **options) -> None:
    """``figure.savefig(path, **options)`` atomically (:func:`~.core.library.write_atomically`), the format from
    the suffix."""
    suffix = Path(path).suffix.lstrip(".").lower() or None
    write_atomically(path, lambda stream: figure.savefig(stream, format=suffix, **options))


def write_json_atomically(path, document) -> None:
    """Write ``document`` as indented JSON to ``path`` atomically (:func:`write_text_atomically`)."""
    write_text_atomically(path, json.dumps(document, indent=2))
