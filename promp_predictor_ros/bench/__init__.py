"""``promp-predictor bench``: the real-time budget of the predictors.

One module per concern, each importing only those above it in this list:

- :mod:`.settings`: the sizes of a run (:class:`BenchSettings`) and the synthetic movement's clock;
- :mod:`.machine`: the CPU, load, numpy and BLAS the numbers depend on;
- :mod:`.core_timing`: synthetic libraries and movements, and the latency of one update of the
  library method (at checkpoints k, per phase bin of whole movements, at one phase after k samples)
  and of the baseline;
- :mod:`.peer`: the same step done with ``movement_primitives``;
- :mod:`.flops`: the FLOP model of one library update and the dense matmul rate of this machine;
- :mod:`.node_harness`: the node end to end at 1 kHz (publisher process, node subprocess, probe);
- :mod:`.report`: a whole run, its targets, its tables and JSON, and the command itself.
"""

from .report import cmd_bench, register, run_bench
from .settings import BenchSettings

__all__ = ["BenchSettings", "cmd_bench", "register", "run_bench"]
