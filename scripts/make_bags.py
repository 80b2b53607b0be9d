#!/usr/bin/env python3
"""Make the bundled bags and libraries from synthetic movements (deterministic, seeded).

Writes, relative to the repository:

* ``bags/arm_demos``, ``bags/arm_test``: a 7-joint arm (``sensor_msgs/JointState``
  on ``/joint_states``, joints ``joint1`` .. ``joint7``, 100 Hz) resting at a home
  posture between movements;
* ``bags/point_demos``, ``bags/point_test``: a pen tip drawing shapes on a table
  (``geometry_msgs/PointStamped`` on ``/tool_tip``, frame ``table``, metres,
  50 Hz, 0.1 mm tracking noise): approach, draw, lift back to the rest point;
* ``bags/point_repeat``: the pen drawing one shape the library has never seen
  (a star) three times, with the small variation of a person repeating it;
* a ``std_msgs/String`` topic ``/movement_markers`` in each bag, ``start:<name>``
  before and ``end`` after every movement (see :mod:`promp_predictor_ros.bagtools`);
* ``config/arm_library.npz`` and ``config/point_library.yaml``, trained from the
  demonstration bags with :func:`demos_from_bag` split by the markers.

Every movement is a sequence of minimum-jerk segments between via-points (the
wave adds a windowed oscillation, the circle a minimum-jerk sweep of the
angle); each demonstration varies its amplitudes, via-point times and, by 15 %
(standard deviation), its duration about 2.5 s for the arm and 3 s for the pen.
The test bags hold new draws of every library movement at 1x, 0.7x and 1.4x
the mean speed (durations within 3 % of the mean's / speed) and novel ones at
1x: scaled, shifted, a combination of two primitives and, for the pen, a shape
the library has never seen.

Run: ``.venv/bin/python scripts/make_bags.py``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from promp_predictor_ros.bagtools import (
    BagWriter,
    demos_from_bag,
    joint_state_message,
    point_stamped_message,
    string_message,
)
from promp_predictor_ros.core import ProMPLibrary
from promp_predictor_ros.core.calibration import with_calibration_spreads
from promp_predictor_ros.core.timing import with_duration_errors

ROOT = Path(__file__).resolve().parent.parent
MARKER_TOPIC = "/movement_markers"
#: Bag time starts at 2025-01-01T00:00:00Z.
EPOCH_NS = 1_735_689_600 * 10**9
N_BASIS = 25
DEMOS_PER_PRIMITIVE = 8

JOINTS = [f"joint{i}" for i in range(1, 8)]
ARM_TOPIC = "/joint_states"
ARM_RATE = 100.0
HOME = np.array([0.0, -0.6, 0.0, -2.0, 0.0, 1.6, 0.8])

PEN_TOPIC = "/tool_tip"
PEN_RATE = 50.0
PEN_FRAME = "table"
PEN_REST = np.array([0.40, 0.0, 0.10])
PEN_NOISE = 1e-4


def minimum_jerk(s: np.ndarray) -> np.ndarray:
    """The minimum-jerk time scaling 10 s^3 - 15 s^4 + 6 s^5 of s in [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10.0 + s * (-15.0 + 6.0 * s))


def via_points(phase: np.ndarray, times, points) -> np.ndarray:
    """Minimum-jerk segments through ``points`` (K, D) at ``times`` (K,), evaluated at ``phase``."""
    times, points = np.asarray(times, dtype=float), np.asarray(points, dtype=float)
    segment = np.clip(np.searchsorted(times, phase, side="right") - 1, 0, len(times) - 2)
    local = (phase - times[segment]) / (times[segment + 1] - times[segment])
    return points[segment] + (points[segment + 1] - points[segment]) * minimum_jerk(local)[:, None]


# ----------------------------------------------------------------------- arm
#: Via-points of each arm primitive: (phase, offset from HOME).
ARM_PRIMITIVES = {
    "reach": ([0.0, 0.55, 1.0],
              [np.zeros(7), [0.6, 0.5, 0.0, 0.9, 0.0, -0.3, 0.0], np.zeros(7)]),
    "wave": ([0.0, 0.25, 0.8, 1.0],
             [np.zeros(7), [0.0, -0.3, 0.0, 0.8, 0.0, -0.6, 0.0], [0.0, -0.3, 0.0, 0.8, 0.0, -0.6, 0.0],
              np.zeros(7)]),
    "lift": ([0.0, 0.35, 0.7, 1.0],
             [np.zeros(7), [-0.4, 0.6, 0.0, 0.3, 0.0, 0.4, 0.0], [-0.4, 0.1, 0.0, -0.3, 0.0, 0.2, 0.0],
              np.zeros(7)]),
}
#: Mean duration of an arm movement at speed 1, s.
ARM_DURATION = 2.5
#: Relative standard deviation of a demonstration's duration (people repeat a movement about ±15 % faster or slower).
DURATION_SPREAD = 0.15
#: Relative standard deviation of a test movement's duration about the mean duration / its speed.
TEST_DURATION_SPREAD = 0.03
#: Relative standard deviation of the duration of the repetitions in ``point_repeat``.
REPEAT_DURATION_SPREAD = 0.05
#: Speeds, relative to the demonstrations' mean, of the test bags' extra draws of the library movements.
TEST_SPEEDS = (0.7, 1.4)
#: The wave's oscillation of joint5 and joint7: amplitudes, cycles and phase window.
WAVE = {"amplitude": np.array([0.0, 0.0, 0.0, 0.0, 0.45, 0.0, 0.25]), "cycles": 3, "window": (0.25, 0.8)}


def arm_movement(kind: str, phase: np.ndarray, rng: np.random.Generator, gain=1.0, offset=0.0) -> np.ndarray:
    """Joint positions (T, 7) of one arm movement over ``phase`` in [0, 1].

    ``gain`` scales and ``offset`` shifts the via-points between the first and
    the last (which stay at HOME); the demonstration's random variation comes on top.
    """
    times, offsets = ARM_PRIMITIVES[kind]
    times = np.array(times, dtype=float)
    times[1:-1] += rng.normal(0.0, 0.02, len(times) - 2)
    offsets = np.array(offsets, dtype=float)
    inner = slice(1, len(offsets) - 1)
    offsets[inner] = (offsets[inner] * gain * (1.0 + rng.normal(0.0, 0.08, 7))
                      + offset + rng.normal(0.0, 0.03, 7))
    if kind == "wave":
        offsets[2] = offsets[1]          # the arm holds its raised posture while it waves
    positions = HOME + via_points(phase, times, offsets)
    if kind == "wave":
        start, stop = WAVE["window"]
        u = np.clip((phase - start) / (stop - start), 0.0, 1.0)
        amplitude = WAVE["amplitude"] * gain * (1.0 + rng.normal(0.0, 0.1))
        positions += np.outer(np.sin(np.pi * u) ** 2 * np.sin(2 * np.pi * WAVE["cycles"] * u), amplitude)
    return positions


def movement_duration(mean: float, rng: np.random.Generator, speed: float, spread: float) -> float:
    """A duration about ``mean / speed`` with relative standard deviation ``spread``."""
    return mean / speed * (1.0 + rng.normal(0.0, spread))


def arm_recipe(label: str, rng: np.random.Generator, speed: float = 1.0, spread: float = DURATION_SPREAD):
    """Duration and phase -> positions of the movement ``label`` (a primitive or a novel variant)."""
    novel = {
        "reach_far": ("reach", {"gain": 1.4}),                         # scaled
        "wave_high": ("wave", {"offset": np.array([0.0, -0.35, 0.0, 0.4, 0.0, 0.0, 0.0])}),  # shifted
    }
    if label == "reach_and_wave":                                      # a combination of two primitives
        duration = movement_duration(ARM_DURATION, rng, speed, spread)
        return duration, lambda phase: 0.5 * (arm_movement("reach", phase, rng)
                                              + arm_movement("wave", phase, rng))
    kind, variation = novel.get(label, (label, {}))
    duration = movement_duration(ARM_DURATION, rng, speed, spread)
    return duration, lambda phase: arm_movement(kind, phase, rng, **variation)


# ----------------------------------------------------------------------- pen
PEN_SHAPES = ("circle", "triangle", "zigzag")
PEN_DURATION = 3.0
#: Phases of the approach's end and the lift's start.
PEN_DRAW = (0.18, 0.82)


def pen_shape(kind: str, s: np.ndarray) -> np.ndarray:
    """Unit-size shape ``kind`` in the table plane, (T, 2), at progress ``s`` in [0, 1] along it."""
    if kind == "circle":
        angle = 2 * np.pi * minimum_jerk(s)
        return np.column_stack([np.cos(angle) - 1.0, np.sin(angle)])
    if kind == "triangle":
        return via_points(s, [0.0, 1 / 3, 2 / 3, 1.0], [[0.0, 0.0], [-1.5, 0.9], [-1.5, -0.9], [0.0, 0.0]])
    if kind == "zigzag":
        return via_points(s, np.linspace(0.0, 1.0, 6),
                          [[0.0, 0.0], [-0.4, 0.8], [-0.8, -0.8], [-1.2, 0.8], [-1.6, -0.8], [-2.0, 0.0]])
    if kind == "square":
        return via_points(s, np.linspace(0.0, 1.0, 5),
                          [[0.0, 0.0], [0.0, 1.0], [-1.6, 1.0], [-1.6, 0.0], [0.0, 0.0]])
    if kind == "star":                   # a five-pointed star drawn in one stroke, from its rightmost point
        angle = -4 * np.pi / 5 * np.arange(6)
        return via_points(s, np.linspace(0.0, 1.0, 6), np.column_stack([np.cos(angle) - 1.0, np.sin(angle)]))
    raise KeyError(kind)


def pen_movement(kind: str, phase: np.ndarray, rng: np.random.Generator, size=(1.0, 1.0), offset=(0.0, 0.0)):
    """Pen tip positions (T, 3): approach the table, draw ``kind`` (scaled by ``size``), lift back."""
    draw_start, draw_end = PEN_DRAW + rng.normal(0.0, 0.01, 2)
    radius = 0.05 * np.asarray(size) * (1.0 + rng.normal(0.0, 0.07))
    start = PEN_REST[:2] + np.array([0.0, -0.02]) + np.asarray(offset) + rng.normal(0.0, 0.004, 2)
    down = np.append(start, 0.0)
    s = np.clip((phase - draw_start) / (draw_end - draw_start), 0.0, 1.0)
    drawn = np.column_stack([start + radius * pen_shape(kind, s), np.zeros_like(phase)])
    end = drawn[-1]
    approach = via_points(phase, [0.0, draw_start], [PEN_REST, down])
    lift = via_points(phase, [draw_end, 1.0], [end, PEN_REST])
    return np.where((phase < draw_start)[:, None], approach, np.where((phase > draw_end)[:, None], lift, drawn))


def pen_recipe(label: str, rng: np.random.Generator, speed: float = 1.0, spread: float = DURATION_SPREAD):
    """Duration and phase -> positions of the pen movement ``label``."""
    novel = {
        "circle_large": ("circle", {"size": (1.5, 1.5), "offset": (0.03, 0.02)}),   # scaled and shifted
        "ellipse": ("circle", {"size": (1.4, 0.7)}),                                # scaled per axis
        "square": ("square", {}),                                                   # a shape not in the library
        "star": ("star", {}),                                                       # another, for point_repeat
    }
    kind, variation = novel.get(label, (label, {}))
    duration = movement_duration(PEN_DURATION, rng, speed, spread)
    return duration, lambda phase: pen_movement(kind, phase, rng, **variation)


# --------------------------------------------------------------------- bags
def record(path: Path, movements, recipe, rate: float, topic: str, rng: np.random.Generator, rest: np.ndarray,
           to_message, noise: float = 0.0) -> int:
    """Write one bag: a rest, then each movement followed by a rest; returns messages written.

    ``movements``: (label, speed, duration spread) of each, in order; the marker names the label.
    """
    period_ns = int(round(1e9 / rate))
    samples, markers = [], []
    step = 0

    def rest_for(seconds):
        nonlocal step
        n = int(round(seconds * rate))
        samples.extend((step + k, rest) for k in range(n))
        step += n

    rest_for(1.0)
    for label, speed, spread in movements:
        duration, positions_at = recipe(label, rng, speed, spread)
        n = int(round(duration * rate)) + 1
        positions = positions_at(np.linspace(0.0, 1.0, n))
        markers.append((step, f"start:{label}", -1))
        samples.extend((step + k, positions[k]) for k in range(n))
        step += n
        markers.append((step - 1, "end", +1))
        rest_for(rng.uniform(0.8, 1.2))
    latency_ns = rng.integers(500_000, 1_500_000, len(samples))      # receive latency of the recorder
    with BagWriter(path, overwrite=True) as bag:
        for (k, values), latency in zip(samples, latency_ns):
            stamp = EPOCH_NS + k * period_ns
            measured = values + rng.normal(0.0, noise, values.shape) if noise else values
            bag.write(topic, to_message(stamp, measured), stamp + latency)
        for k, text, side in markers:
            # The task layer announces a start 1 ms before the movement's first sample and its end 1 ms after the last.
            bag.write(MARKER_TOPIC, string_message(text), EPOCH_NS + k * period_ns + int(latency_ns[k]) + side * 10**6)
    return len(samples) + len(markers)


def demo_movements(names, rng: np.random.Generator) -> list:
    """:data:`DEMOS_PER_PRIMITIVE` demonstrations of each primitive, shuffled."""
    labels = [name for name in names for _ in range(DEMOS_PER_PRIMITIVE)]
    rng.shuffle(labels)
    return [(label, 1.0, DURATION_SPREAD) for label in labels]


def evaluation_movements(primitives, novel) -> list:
    """A draw of each primitive at speed 1, then at each of :data:`TEST_SPEEDS`, then the novel movements."""
    return ([(name, speed, TEST_DURATION_SPREAD) for speed in (1.0, *TEST_SPEEDS) for name in primitives]
            + [(name, 1.0, TEST_DURATION_SPREAD) for name in novel])


def train(bag: Path, topic: str, out: Path) -> ProMPLibrary:
    demos, stamps, dof_names = demos_from_bag(bag, topic, marker_topic=MARKER_TOPIC)
    library = ProMPLibrary.train(demos, n_basis=N_BASIS, timestamps=stamps, dof_names=dof_names)
    library = with_calibration_spreads(with_duration_errors(library, demos, stamps), demos, stamps)
    library.save(out)
    return library


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=20240601)
    parser.add_argument("--bags", type=Path, default=ROOT / "bags")
    parser.add_argument("--config", type=Path, default=ROOT / "config")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    args.bags.mkdir(parents=True, exist_ok=True)

    def arm_message(stamp, positions):
        return joint_state_message(stamp, JOINTS, positions)

    def pen_message(stamp, xyz):
        return point_stamped_message(stamp, xyz, PEN_FRAME)

    jobs = [
        ("arm_demos", demo_movements(ARM_PRIMITIVES, rng), arm_recipe, ARM_RATE, ARM_TOPIC, HOME, arm_message,
         0.0),
        ("arm_test", evaluation_movements(ARM_PRIMITIVES, ["reach_far", "wave_high", "reach_and_wave"]),
         arm_recipe, ARM_RATE, ARM_TOPIC, HOME, arm_message, 0.0),
        ("point_demos", demo_movements(PEN_SHAPES, rng), pen_recipe, PEN_RATE, PEN_TOPIC, PEN_REST,
         pen_message, PEN_NOISE),
        ("point_test", evaluation_movements(PEN_SHAPES, ["circle_large", "ellipse", "square"]),
         pen_recipe, PEN_RATE, PEN_TOPIC, PEN_REST, pen_message, PEN_NOISE),
        ("point_repeat", [("star", 1.0, REPEAT_DURATION_SPREAD)] * 3, pen_recipe, PEN_RATE, PEN_TOPIC, PEN_REST,
         pen_message, PEN_NOISE),
    ]
    for name, movements, recipe, rate, topic, rest, to_message, noise in jobs:
        count = record(args.bags / name, movements, recipe, rate, topic, rng, rest, to_message, noise)
        size = sum(f.stat().st_size for f in (args.bags / name).iterdir())
        print(f"wrote {args.bags / name}: {count} messages, {len(movements)} movements, {size / 1e6:.2f} MB")
    args.config.mkdir(parents=True, exist_ok=True)
    for bag, topic, out in [("arm_demos", ARM_TOPIC, "arm_library.npz"),
                            ("point_demos", PEN_TOPIC, "point_library.yaml")]:
        library = train(args.bags / bag, topic, args.config / out)
        print(f"wrote {args.config / out}: {', '.join(library.names)} over {', '.join(library.dof_names)}, "
              f"mean duration {library.duration:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
