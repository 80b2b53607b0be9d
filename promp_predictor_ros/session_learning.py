"""Online library growth around a :class:`~promp_predictor_ros.session.PredictionSession` (issue 14).

The same object serves the offline replay and the node: after every sample it is shown the
session's outcome (:meth:`SessionLearning.observe`), which it records; at the end of a
movement (the session ends it, or :meth:`SessionLearning.end_movement` is called at a reset, a
marker, the end of the data) the core's :class:`~.core.learning.Learner` decides. A grown
library takes effect from the next movement: it is swapped into the session right away in start
modes ``motion`` and ``first_sample``, and at the next :meth:`SessionLearning.before_reset` in
mode ``service`` (where nothing is predicted until the next reset anyway).
"""

from __future__ import annotations

from .core import ProMPLibrary
from .core.learning import LEARNING_PARAMETERS, Decision, Learner, LearningMode, MovementRecorder
from .session import PredictionSession, PreparedLibrary, StartMode, Status, build_predictor

#: Names of the learning parameters (besides ``learning``, the mode).
LEARNING_PARAMETER_NAMES = tuple(spec.name for spec in LEARNING_PARAMETERS)
#: The ``path`` a library grown in memory is prepared under (the session's messages name it).
LEARNED_LIBRARY = "<learned library>"


class SessionLearning:
    """Learning from the movements of one session.

    Parameters
    ----------
    session : PredictionSession
    mode : LearningMode or str
    parameters : dict, optional
        Learning parameters (:data:`LEARNING_PARAMETER_NAMES`).

    Attributes
    ----------
    learner : Learner
        Its ``library`` is the grown library, its ``counts`` the decisions.
    decisions : list of Decision
        Every decision, in order.
    """

    def __init__(self, session: PredictionSession, mode: LearningMode | str = LearningMode.SUGGEST,
                 parameters: dict | None = None):
        self.session = session
        self.learner = Learner(session.library, mode, parameters, rest_speed=session.parameters["start_speed"])
        self.recorder = MovementRecorder()
        self.decisions: list[Decision] = []
        self._pending: ProMPLibrary | None = None

    @property
    def library(self) -> ProMPLibrary:
        return self.learner.library

    def observe(self, outcome) -> Decision | None:
        """Record one sample's outcome (the sample itself when it was processed or published); returns the
        decision when the outcome ended a movement (None in mode ``off``)."""
        decision = None
        if outcome.ended is not None or (outcome.started and self.recorder.active):
            decision = self.end_movement(str(outcome.ended or "reset"))
        if outcome.started:
            if not self.session.in_movement:        # a grown library swapped in has restarted the session
                return decision
            self.recorder.start()
        if outcome.status in (Status.PROCESSED, Status.PUBLISHED):
            self.recorder.add(outcome.stamp, outcome.values, outcome.prediction.contributions)
        elif outcome.status == Status.DROPPED:
            self.recorder.drop()
        return decision

    def end_movement(self, reason: str) -> Decision | None:
        """The movement under way, if any, has ended (``reason``): decide, and apply in mode ``auto``."""
        movement = self.recorder.finish(reason)
        decision = self.learner.end_of_movement(movement)
        if decision is not None:
            self.decisions.append(decision)
            if decision.applied:
                self._grown()
        return decision

    def learn_last(self) -> Decision:
        """Apply the last decision (an ``ignored`` movement is added as a new primitive); see
        :meth:`~.core.learning.Learner.learn_last`."""
        decision = self.learner.learn_last()
        self._grown()
        return decision

    def before_reset(self) -> None:
        """The session is about to reset (``~/reset``, a start marker): a grown library waiting is swapped in."""
        if self._pending is not None:
            self._swap()

    def _grown(self) -> None:
        self._pending = self.learner.library
        if self.session.parameters["start_mode"] != StartMode.SERVICE:
            self._swap()

    def _swap(self) -> None:
        library, self._pending = self._pending, None
        session = self.session
        parameters = session.predictor_parameters()
        predictor = build_predictor(session.method, library, parameters)
        session.use_library(PreparedLibrary(LEARNED_LIBRARY, library, predictor, session.method, parameters))
