"""The sizes of a benchmark run and the synthetic movement's clock (imported by every bench module)."""

from __future__ import annotations

from dataclasses import dataclass

from ..session import NUMERIC_PARAMETERS

#: Samples of the synthetic movement: 2 s at 1 kHz, so sample k lies at phase k / 2000.
MOVEMENT_DURATION = 2.0
SAMPLE_RATE = 1000.0


@dataclass(frozen=True)
class BenchSettings:
    """Sizes of one benchmark run.

    Attributes
    ----------
    dofs, primitives, basis_sizes : tuple of int
        The grid of D, N and M.
    horizon : int
        Phases T of every prediction.
    movement_samples : int
        Samples of the synthetic movement up to phase 1.
    overrun : float
        Phase past 1 the library method is also driven to, as the node's
        movements run until their phase passes ``1 + overrun`` (the node's
        default).
    phase_bin_width : float
        Width of the phase bins over which the library method's whole
        movements are timed.
    checkpoints : tuple of int
        Sample counts k at which latency is reported.
    window : int
        Library updates timed per checkpoint and movement: the ``window``
        samples up to k (at most k / 2).
    repetitions : int
        Movements driven through the library predictor per configuration.
    flat_phase : float
        The one phase the library method is timed at after each checkpoint's
        k samples.
    baseline_work : int
        The baseline is timed for about ``baseline_work / k`` updates at k
        (between ``min_updates`` and ``window``): its cost grows with k.
    min_updates : int
    peer_window : int
        movement_primitives steps timed per checkpoint.
    node_seconds : float
        Seconds of 1 kHz input into the node (0 skips the node).
    target : tuple of int
        (D, N, M) of the targets.
    """

    dofs: tuple = (1, 7)
    primitives: tuple = (2, 5, 10)
    basis_sizes: tuple = (15, 25, 35)
    horizon: int = 100
    movement_samples: int = 2000
    overrun: float = NUMERIC_PARAMETERS["overrun"].default
    phase_bin_width: float = 0.1
    checkpoints: tuple = (100, 500, 1000, 2000)
    window: int = 200
    repetitions: int = 4
    flat_phase: float = 0.5
    baseline_work: int = 20000
    min_updates: int = 5
    peer_window: int = 50
    node_seconds: float = 30.0
    target: tuple = (7, 5, 25)

    @classmethod
    def quick(cls, node_seconds: float = 2.0) -> BenchSettings:
        """A tiny grid that runs in seconds (for tests); its numbers are not the targets' conditions."""
        return cls(dofs=(7,), primitives=(5,), basis_sizes=(25,), movement_samples=200,
                   checkpoints=(20, 100, 200), window=10, repetitions=1, baseline_work=200,
                   min_updates=3, peer_window=5, node_seconds=node_seconds)

    @property
    def half_checkpoint(self) -> int:
        """The checkpoint nearest the middle of the movement (k = 1000 of 2000)."""
        return min(self.checkpoints, key=lambda k: abs(k - self.movement_samples / 2))

    @property
    def overrun_samples(self) -> int:
        """Samples of a movement driven to phase ``1 + overrun`` (sample n at phase n / movement_samples)."""
        return round(self.movement_samples * (1.0 + self.overrun))

    @property
    def phase_bins(self) -> int:
        """Phase bins of width ``phase_bin_width`` from 0 to ``1 + overrun``."""
        return max(1, round((1.0 + self.overrun) / self.phase_bin_width))
