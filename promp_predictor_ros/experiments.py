"""The paper's Sec. IV on a reconstruction of its two 1-D primitives and test trajectories Tr1-Tr8.

The paper gives its primitives and trajectories only as figures. :func:`paper_setup`
rebuilds them: two bell-shaped movements of different height, width and position
learnt from noisy demonstrations, and eight trajectories of growing novelty whose
Table I metrics are of the same order as the paper's.
"""

from __future__ import annotations

import numpy as np

from .core import ProMPLibrary

#: Samples of every test trajectory, uniform over phase [0, 1].
N_SAMPLES = 100
#: Demonstrations per primitive and basis functions of the reconstructed library.
N_DEMOS = 15
N_BASIS = 25
#: Standard deviation of the white sensor noise added to every demonstration sample.
DEMO_NOISE = 0.02
#: Every demonstration also deviates from its bell by smooth local noise: white noise
#: smoothed by a Gaussian kernel of this width in phase, scaled to this standard deviation.
DEMO_WANDER_STD = 0.1
DEMO_WANDER_LENGTH = 0.03

#: Each primitive's demonstrations are ``base + amplitude * exp(-(z - center)^2 / (2 width^2))``
#: with every shape parameter drawn from N(mean, std) per demonstration. The global
#: variation is kept small next to the local one on purpose: a primitive whose
#: demonstrations differ mainly by an offset (or a gain) learns that offset as a
#: principal direction of Sigma_w, and conditioning (Eq. 2) then extrapolates any
#: shift (or scaling), which would make Tr2 (Tr3) in-library for the baseline.
PRIMITIVE_SHAPES = {
    "primitive_1": {"base": (0.5, 0.02), "amplitude": (1.5, 0.05), "center": (0.4, 0.01), "width": (0.12, 0.005)},
    "primitive_2": {"base": (0.0, 0.02), "amplitude": (3.0, 0.05), "center": (0.65, 0.01), "width": (0.18, 0.005)},
}

#: How each test trajectory relates to the library (the paper's Sec. IV).
TRAJECTORY_KINDS = {
    "Tr1": "in-library: a fresh demonstration of primitive 1",
    "Tr2": "Tr1 shifted by +2",
    "Tr3": "Tr1 scaled by 1.7",
    "Tr4": "asymmetric Gaussian (left width 0.08, right width 0.3)",
    "Tr5": "Tr4 shifted by +1.5",
    "Tr6": "0.6 x primitive 1 mean + 0.5 x primitive 2 mean",
    "Tr7": "primitive 1's shape with its right-hand side inverted about the peak",
    "Tr8": "periodic: 1 + 4 sin(4 pi z)",
}
TR2_SHIFT = 2.0
TR3_SCALE = 1.7
TR5_SHIFT = 1.5
TR6_COEFFICIENTS = (0.6, 0.5)


def bump(phase, base, amplitude, center, width):
    """A Gaussian bell ``base + amplitude * exp(-(z - center)^2 / (2 width^2))``."""
    return base + amplitude * np.exp(-0.5 * ((phase - center) / width) ** 2)


def asymmetric_bump(phase, base, amplitude, center, left_width, right_width):
    """A Gaussian bell with different widths left and right of its peak."""
    width = np.where(phase < center, left_width, right_width)
    return bump(phase, base, amplitude, center, width)


def _demonstration(rng, shape, phase):
    """One noisy demonstration of a bell ``shape`` (see :data:`PRIMITIVE_SHAPES`)."""
    drawn = {key: rng.normal(mean, std) for key, (mean, std) in shape.items()}
    kernel = np.exp(-0.5 * ((phase[:, None] - phase[None, :]) / DEMO_WANDER_LENGTH) ** 2)
    kernel /= np.sqrt((kernel ** 2).sum(axis=1, keepdims=True))   # unit variance per sample
    wander = DEMO_WANDER_STD * (kernel @ rng.normal(0.0, 1.0, phase.size))
    return bump(phase, **drawn) + wander + rng.normal(0.0, DEMO_NOISE, phase.size)


def paper_setup(seed: int = 0):
    """The two-primitive library and Tr1-Tr8 of the paper's Sec. IV, rebuilt.

    Parameters
    ----------
    seed : int
        Seed of every random draw (demonstrations and Tr1): the same seed gives
        the same library and trajectories.

    Returns
    -------
    library : ProMPLibrary
        ``primitive_1`` and ``primitive_2``, each trained on :data:`N_DEMOS`
        noisy demonstrations (:data:`PRIMITIVE_SHAPES`) with :data:`N_BASIS`
        basis functions.
    trajectories : dict of str to ndarray, shape (N_SAMPLES,)
        Tr1-Tr8 (:data:`TRAJECTORY_KINDS`), sample k at phase k / (N_SAMPLES - 1).
    """
    rng = np.random.default_rng(seed)
    phase = np.linspace(0.0, 1.0, N_SAMPLES)
    demos = {name: [_demonstration(rng, shape, phase) for _ in range(N_DEMOS)]
             for name, shape in PRIMITIVE_SHAPES.items()}
    library = ProMPLibrary.train(demos, n_basis=N_BASIS)
    mean_1, mean_2 = (library[name].trajectory(library.basis, phase)[0][:, 0] for name in PRIMITIVE_SHAPES)

    tr1 = _demonstration(rng, PRIMITIVE_SHAPES["primitive_1"], phase)
    tr4 = asymmetric_bump(phase, base=0.5, amplitude=4.0, center=0.3, left_width=0.08, right_width=0.3)
    shape_1 = {key: mean for key, (mean, _) in PRIMITIVE_SHAPES["primitive_1"].items()}
    rising = bump(phase, **shape_1)
    peak = shape_1["base"] + shape_1["amplitude"]
    tr7 = np.where(phase < shape_1["center"], rising, 2.0 * peak - rising)
    trajectories = {
        "Tr1": tr1,
        "Tr2": tr1 + TR2_SHIFT,
        "Tr3": TR3_SCALE * tr1,
        "Tr4": tr4,
        "Tr5": tr4 + TR5_SHIFT,
        "Tr6": TR6_COEFFICIENTS[0] * mean_1 + TR6_COEFFICIENTS[1] * mean_2,
        "Tr7": tr7,
        "Tr8": 1.0 + 4.0 * np.sin(4.0 * np.pi * phase),
    }
    return library, trajectories
