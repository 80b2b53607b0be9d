"""Hostile JointState samples (issue 11): one class per way a sample can be wrong, and the drop reasons each counts as.

``HOSTILE_CLASSES`` maps a class name to a :class:`HostileClass`: how to build one such
message for the 7-joint arm library (``config/arm_library.npz``) at a stamp, and the drop
reasons the node may count it under. ``good_sample`` builds a valid one. The node's DDS test
(``test_node_process.py``) and ``scripts/soak.py`` send them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

JOINTS = tuple(f"joint{i}" for i in range(1, 8))
HOME = np.array([0.0, -0.6, 0.0, -2.0, 0.0, 1.6, 0.8])


def stamp_message(seconds: float) -> Time:
    nanoseconds = round(seconds * 1e9)
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def joint_state(stamp, positions, names=JOINTS) -> JointState:
    """A JointState at ``stamp`` (float seconds, or a ``builtin_interfaces/Time``)."""
    message = JointState(name=list(names), position=[float(p) for p in positions])
    message.header.stamp = stamp if isinstance(stamp, Time) else stamp_message(stamp)
    return message


def good_sample(stamp: float) -> JointState:
    """A valid sample of a slow motion around the arm's home pose (period 4 s)."""
    return joint_state(stamp, HOME + 0.2 * np.sin(2 * np.pi * stamp / 4.0 + np.arange(7)))


@dataclass(frozen=True)
class HostileClass:
    """How to build one hostile message at a stamp (with a random generator), and what it is dropped as."""

    build: object
    reasons: frozenset


def _far_stamp(stamp: float, rng, sign: int) -> float:
    return stamp + sign * rng.uniform(1e3, 1e8)


HOSTILE_CLASSES = {
    "nan": HostileClass(lambda t, rng: joint_state(t, np.where(np.arange(7) == rng.integers(7), np.nan, HOME)),
                        frozenset({"non_finite"})),
    "inf": HostileClass(lambda t, rng: joint_state(t, np.where(np.arange(7) == rng.integers(7),
                                                               rng.choice([-np.inf, np.inf]), HOME)),
                        frozenset({"non_finite"})),
    # Finite but absurd: the predictor refuses them (out_of_range) or fails on them (predictor_error).
    "1e300": HostileClass(lambda t, rng: joint_state(t, np.full(7, 1e300)),
                          frozenset({"out_of_range", "predictor_error"})),
    "plus_minus_1e300": HostileClass(lambda t, rng: joint_state(t, 1e300 * (-1.0) ** np.arange(7)),
                                     frozenset({"out_of_range", "predictor_error"})),
    "wrong_names": HostileClass(lambda t, rng: joint_state(t, HOME, [f"other{i}" for i in range(7)]),
                                frozenset({"missing_joint"})),
    "missing_joint": HostileClass(lambda t, rng: joint_state(t, HOME[:6], JOINTS[:6]),
                                  frozenset({"missing_joint"})),
    "six_joints_and_another": HostileClass(lambda t, rng: joint_state(t, [*HOME[:6], 0.0], [*JOINTS[:6], "other"]),
                                           frozenset({"missing_joint"})),
    "duplicate_joint": HostileClass(lambda t, rng: joint_state(t, [*HOME, HOME[0]], [*JOINTS, JOINTS[0]]),
                                    frozenset({"duplicate_joint"})),
    "length_mismatch": HostileClass(lambda t, rng: joint_state(t, HOME[:6], JOINTS),
                                    frozenset({"length_mismatch"})),
    "nanosec_overflow": HostileClass(lambda t, rng: joint_state(Time(sec=int(t), nanosec=4_294_967_295), HOME),
                                     frozenset({"invalid_stamp"})),
    "stamp_far_ahead": HostileClass(lambda t, rng: joint_state(_far_stamp(t, rng, 1), HOME),
                                    frozenset({"stamp_jump"})),
    "stamp_backwards": HostileClass(lambda t, rng: joint_state(_far_stamp(t, rng, -1), HOME),
                                    frozenset({"stamp_not_increasing"})),
}
