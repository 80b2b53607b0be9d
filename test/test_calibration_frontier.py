"""The hindsight oracle of ``scripts/calibration_report.py frontier``: its bound against a brute-force optimum."""

import sys
from pathlib import Path

import numpy as np

from promp_predictor_ros.core.metrics import gaussian_crps

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
from calibration_report import NOVEL_TARGET, ORACLE_FACTORS, bin_sums, oracle  # noqa: E402


def fed_movements(rng, error_sd, n_movements=6, n_samples=40, n_dofs=2):
    """Movements as ``fed_remainders`` gives them at one fraction: raw variance 1, the calibrated one 1, errors
    N(0, error_sd^2), leads within the first lead node (one cell per DoF)."""
    movements = []
    for _ in range(n_movements):
        truth = rng.normal(0.0, error_sd, (n_samples, n_dofs))
        remainder = (truth, np.zeros_like(truth), np.ones_like(truth))
        movements.append([(remainder, remainder, np.full(n_samples, 0.01), ())])
    return movements


def test_the_oracles_dual_bound_is_below_the_brute_force_optimum_and_its_achieved_ratio_above():
    """In-library errors as the raw band says, novel ones 10x wider: the novel coverage target needs a factor of
    about 40, which costs the in-library CRPS; the dual bound is at most the best factor pair found by brute force,
    the achieved ratio and the best single factor at least it, and all are above 1 (no shared factor keeps CRPS at
    raw)."""
    rng = np.random.default_rng(0)
    in_library, novel = fed_movements(rng, 1.0), fed_movements(rng, 10.0)
    bound, achieved, achieved_cover, unconstrained, one_ratio, one_factor = oracle(in_library, novel, 0, False)
    crps, _ = bin_sums(in_library, 0, False)
    _, cover = bin_sums(novel, 0, False)
    one = list(ORACLE_FACTORS).index(1.0)
    raw = crps[:, :, one].sum()
    cells = crps[0] / raw, cover[0]                              # (D, F): both DoFs in the first lead node
    best = min(cells[0][0, i] + cells[0][1, j] for i in range(len(ORACLE_FACTORS)) for j in range(len(ORACLE_FACTORS))
               if cells[1][0, i] + cells[1][1, j] >= NOVEL_TARGET)
    assert bound <= best + 1e-9 <= achieved + 1e-9
    assert best <= one_ratio + 1e-9                                # one factor for both DoFs: a special case
    assert 30 < one_factor < 60
    assert achieved_cover >= NOVEL_TARGET
    assert achieved - bound < 0.15 and bound > 1.5                 # the grid of factors: a small duality gap
    assert unconstrained <= 1.0 and unconstrained > 0.9          # the raw band is about right in the library
    raw_crps = [np.mean(gaussian_crps(mean, variance, truth)) for ((truth, mean, variance), *_), in in_library]
    np.testing.assert_allclose(raw, np.mean(raw_crps), rtol=1e-12)  # the cells sum to the group's raw CRPS

