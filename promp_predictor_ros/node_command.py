"""The ``predictor_node`` command: the node's start-up and run, with signals handled from the first import on.

Importing the node (numpy, scipy, numba, rclpy) takes a second or more, in which
Python's own handlers would print a ``KeyboardInterrupt`` traceback for SIGINT
and end the process silently for SIGTERM. This module imports only the standard
library, installs a :class:`SignalGuard` and only then imports the node
(:func:`promp_predictor_ros.node.run`). A SIGINT or SIGTERM while the node
starts ends it with one line and exit status 130 (SIGINT) or 2 (SIGTERM); once
the node runs, either stops it cleanly (status 0).

``python -m promp_predictor_ros.node_command`` and the console scripts
(``predictor_node``, ``ros2 run promp_predictor_ros predictor_node``) start
here; ``python -m promp_predictor_ros.node`` does too, but only after its module's
own imports.
"""

from __future__ import annotations

import os
import signal
import sys
from enum import Enum
from pathlib import Path

#: The exit status of a start-up that a signal interrupted.
INTERRUPTED_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 2}


class StartUpInterrupted(Exception):
    """A SIGINT or SIGTERM arrived while the node was starting."""

    def __init__(self, signum: int):
        self.signal = signal.Signals(signum)
        super().__init__(f"stopped by {self.signal.name} while starting; the node did not start")

    @property
    def status(self) -> int:
        return INTERRUPTED_STATUS[self.signal]


class Phase(Enum):
    """Where the process is, which decides what a SIGINT or SIGTERM does (:class:`SignalGuard`)."""

    STARTING = "starting"            # raise StartUpInterrupted
    RUNNING = "running"              # note the request to stop; rclpy's handlers, installed once the node
                                     # runs, shut its context down, which ends the spin


class SignalGuard:
    """SIGINT and SIGTERM handlers for the phases of the node's process, as a context manager.

    On entering, the handlers are installed (phase STARTING); on leaving, the
    previous ones are put back. While starting, every signal raises
    :class:`StartUpInterrupted` where the main thread is; :meth:`running`
    raises it again for a signal whose exception was swallowed on its way (by
    a finalizer, say). Once running, a signal is only noted
    (:attr:`stop_requested`): nothing is raised in the middle of the node's work.
    """

    def __init__(self):
        self.phase = Phase.STARTING
        #: The first signal received, if any.
        self.received: signal.Signals | None = None
        self._previous = {}

    def __enter__(self) -> SignalGuard:
        for signum in INTERRUPTED_STATUS:
            self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc_info) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)

    def running(self) -> None:
        """Start-up is over: from now on a signal only asks the node to stop.

        Raises
        ------
        StartUpInterrupted
            If a signal arrived while starting.
        """
        if self.received is not None:
            raise StartUpInterrupted(self.received)
        self.phase = Phase.RUNNING

    @property
    def stop_requested(self) -> bool:
        return self.phase is Phase.RUNNING and self.received is not None

    def _handle(self, signum, frame) -> None:
        if self.received is None:
            self.received = signal.Signals(signum)
        if self.phase is Phase.STARTING:
            raise StartUpInterrupted(signum)


def program_name(argv) -> str:
    """The name the node's messages start with: the command's (``predictor_node`` when run as a module)."""
    name = Path(argv[0]).name if argv else ""
    return "predictor_node" if not name or name.endswith(".py") else name


def report(prog: str, interrupted: StartUpInterrupted) -> int:
    """Print the one line of an interrupted start-up; return its exit status."""
    print(f"{prog}: {interrupted}", file=sys.stderr)
    return interrupted.status


#: The environment variables that set the BLAS/OpenMP libraries' threads, read once when numpy loads them.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS")


def single_threaded_blas(environment=os.environ) -> dict:
    """Set each of :data:`BLAS_THREAD_VARIABLES` that is unset to 1, before numpy is imported; returns what it set.

    The node updates one sample at a time on small matrices: BLAS threads only contend with each other and with
    the rest of the machine (on a loaded 2-core machine a baseline rebuild took 130 s with OpenBLAS's default
    threads, 1 s with one). A variable the user set is left as it is.
    """
    unset = {name: "1" for name in BLAS_THREAD_VARIABLES if not environment.get(name, "").strip()}
    environment.update(unset)
    return unset


def main(args=None) -> int:
    """Run the node until SIGINT or SIGTERM (``predictor_node --help`` for its interface)."""
    argv = sys.argv if args is None else args
    single_threaded_blas()
    with SignalGuard() as guard:
        try:
            from .node import run

            return run(argv, guard)
        except StartUpInterrupted as interrupted:              # while importing, or before run's own guard
            return report(program_name(argv), interrupted)


if __name__ == "__main__":
    sys.exit(main())
