"""Online library growth in the ``promp_predictor`` node (issue 14): parameters, services, ``~/learning``.

:class:`NodeLearning` is attached to a :class:`~promp_predictor_ros.node.PredictorNode`; the node
shows it every sample's outcome and tells it of resets and reloads. The decisions are those of the
offline replay (:class:`~promp_predictor_ros.session_learning.SessionLearning`, the same code); see
docs/learning.md.

- parameters ``learning`` (off | suggest | auto), the thresholds of
  :data:`~.core.learning.LEARNING_PARAMETERS`, ``save_path``;
- ``~/learn_last`` (Trigger): apply the last movement's decision (an ignored movement is added as a
  new primitive); the grown library is used from the next movement;
- ``~/save_library`` (Trigger): write the grown library atomically to ``save_path`` (empty: beside
  ``library_path`` with ``.learned`` before the suffix);
- ``~/learning`` (std_msgs/String): the decision at each end of a movement, as JSON;
- counts in ``/diagnostics``: ``learning``, ``learning_added``, ``learning_merged``,
  ``learning_ignored``, ``learning_applied``, ``primitives``.

``~/reload_library`` (the node's) reverts: the learner starts again from the reloaded file.
"""

from __future__ import annotations

import json
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor

from .core import LibraryFormatError, ProMPLibrary
from .core.learning import LEARNING_DEFAULTS, LEARNING_PARAMETERS, LearningMode, learning_mode, learning_parameters
from .node_interface import LEARNING_SERVICES, LEARNING_TOPIC, LEARNING_TOPIC_NAME, message_class
from .session_learning import SessionLearning

LEARNING_MODE_DESCRIPTION = ("at the end of a movement, 'off': nothing; 'suggest': decide added / merged / ignored and "
                             "publish it on ~/learning; 'auto': also grow the library (from the next movement on)")
SAVE_PATH_DESCRIPTION = ("where ~/save_library writes the grown library; empty: beside library_path with '.learned' "
                         "before its suffix (the library_path file itself only when named here)")
#: Every parameter name this module declares.
NODE_LEARNING_PARAMETERS = ("learning", *(spec.name for spec in LEARNING_PARAMETERS), "save_path")


def learning_parameter_entries() -> list[tuple[str, object, str]]:
    """(name, default, description with its range) of every parameter this module declares, for --help and
    --write-params."""
    return [("learning", str(LearningMode.SUGGEST),
             f"{LEARNING_MODE_DESCRIPTION}; one of {', '.join(str(mode) for mode in LearningMode)}"),
            *((spec.name, int(spec.default) if spec.integer else float(spec.default),
               f"{spec.description}; range {spec.range_text()}") for spec in LEARNING_PARAMETERS),
            ("save_path", "", SAVE_PATH_DESCRIPTION)]


def learned_path(library_path: Path) -> Path:
    """The default ``save_path``: ``arm.npz`` -> ``arm.learned.npz``, beside it."""
    return library_path.with_name(f"{library_path.stem}.learned{library_path.suffix}")


class NodeLearning:
    """The learning of one node.

    Parameters
    ----------
    node : rclpy.node.Node
        Declares the parameters, serves the services and publishes ``~/learning``.
    session : PredictionSession
    lock : threading.Lock
        The node's sample lock (the services take it).
    library_path : Path
        The library file the node loaded.
    descriptor : callable
        ParameterSpec -> ParameterDescriptor with its range (the node's).
    """

    def __init__(self, node, session, lock, library_path: Path, descriptor):
        self.node, self.session, self._lock = node, session, lock
        self.library_path = Path(library_path)
        node.declare_parameter("learning", str(LearningMode.SUGGEST),
                               ParameterDescriptor(description=LEARNING_MODE_DESCRIPTION))
        for spec in LEARNING_PARAMETERS:
            node.declare_parameter(spec.name, int(spec.default) if spec.integer else float(spec.default),
                                   descriptor(spec))
        node.declare_parameter("save_path", "", ParameterDescriptor(description=SAVE_PATH_DESCRIPTION))
        mode = learning_mode(node.get_parameter("learning").value)
        values = {spec.name: node.get_parameter(spec.name).value for spec in LEARNING_PARAMETERS}
        self.learning = SessionLearning(session, mode, values)
        self.save_path = node.get_parameter("save_path").value
        self._publisher = node.create_publisher(message_class(LEARNING_TOPIC.type), f"~/{LEARNING_TOPIC_NAME}", 10)
        handlers = {"learn_last": self._on_learn_last, "save_library": self._on_save_library}
        for name, service_type in LEARNING_SERVICES.items():
            node.create_service(message_class(service_type), f"~/{name}", handlers[name])
        self._movements = 0

    # ------------------------------------------------------------------ samples
    def observe(self, outcome) -> None:
        """After each sample (under the node's lock): record it; publish a decision when a movement ended."""
        if self.learning.learner.mode == LearningMode.OFF:
            return
        self._publish(self.learning.observe(outcome))

    def before_reset(self) -> None:
        """``~/reset`` is about to reset the session (under the lock): the movement under way ends."""
        self._publish(self.learning.end_movement("reset"))
        self.learning.before_reset()

    def reloaded(self, library: ProMPLibrary) -> None:
        """The node swapped in a reloaded library (under the lock): learning starts again from it."""
        learner = self.learning.learner
        self.learning = SessionLearning(self.session, learner.mode, learner.parameters)

    def _publish(self, decision) -> None:
        if decision is None:
            return
        self._movements += 1
        report = {"movement": self._movements, "mode": str(self.learning.learner.mode), **decision.to_json(),
                  "primitives": list(self.learning.library.names)}
        self._publisher.publish(message_class(LEARNING_TOPIC.type)(data=json.dumps(report)))
        what = decision.primitive if decision.primitive else decision.reason
        self.node.get_logger().info(f"learning: movement {decision.evidence.get('ended', '')} -> "
                                    f"{decision.verdict} ({what}){'' if decision.applied else ', not applied'}")

    # ---------------------------------------------------------------- services
    def _on_learn_last(self, request, response):
        try:
            with self._lock:
                decision = self.learning.learn_last()
        except ValueError as error:
            response.success, response.message = False, str(error)
            return response
        response.success = True
        response.message = (f"{decision.verdict} {decision.primitive}; the library has "
                            f"{len(self.learning.library)} primitives from the next movement on")
        self.node.get_logger().info(f"~/learn_last: {response.message}")
        return response

    def target_path(self) -> Path:
        return Path(self.save_path) if self.save_path else learned_path(self.library_path)

    def _on_save_library(self, request, response):
        with self._lock:
            library = self.learning.library
        path = self.target_path()
        try:
            library.save(path)
        except (OSError, ValueError, LibraryFormatError) as error:
            response.success, response.message = False, f"not saved: {error}"
            self.node.get_logger().error(f"~/save_library: {response.message}")
            return response
        response.success = True
        response.message = f"wrote {path}: {len(library)} primitives ({', '.join(library.names)})"
        self.node.get_logger().info(f"~/save_library: {response.message}")
        return response

    # -------------------------------------------------------------- parameters
    def prepare_parameters(self, parameters):
        """Check the learning parameters among ``parameters``; a function that applies them (under the lock).

        The node calls it in its one parameter callback before it changes anything, so that a set refused by
        the session changes no learning parameter either, and the other way round.

        Raises
        ------
        ValueError
            Naming the parameter and why; nothing changed.
        """
        changes = {p.name: p.value for p in parameters if p.name in NODE_LEARNING_PARAMETERS}
        mode = learning_mode(changes["learning"]) if "learning" in changes else None
        thresholds = {name: value for name, value in changes.items() if name in LEARNING_DEFAULTS}
        learning_parameters(thresholds, self.learning.learner.parameters)
        save_path = changes.get("save_path", self.save_path)
        if not isinstance(save_path, str):
            raise ValueError(f"parameter 'save_path' must be a file name, got {save_path!r}")

        def apply() -> None:
            if changes:
                self.learning.learner.configure(mode, **thresholds)
                self.save_path = save_path
        return apply

    def diagnostic_values(self) -> dict:
        """The learning's entries of the node's diagnostic status (under the lock)."""
        learner = self.learning.learner
        return {"learning": str(learner.mode), **{f"learning_{k}": str(v) for k, v in learner.counts.items()},
                "primitives": str(len(self.learning.library))}
