"""Outcome codes of one closed-loop trial (int32 inside jit), each with a message.

Like diffrax's ``RESULTS``: :class:`Outcome` is an ``IntEnum``, so its members are the int32
codes the loop writes (``jnp.where(cond, Outcome.CONVERGED, ...)``) and also name themselves.
"""

from __future__ import annotations

import enum


class Outcome(enum.IntEnum):
    """How a trial ended. ``Outcome(code).message`` says it in words."""

    CONVERGED = 0
    TIMEOUT = 1
    FEATURE_LOST = 2
    DEGENERATE = 3
    NONFINITE = 4
    JOINT_LIMIT = 5
    SINGULAR = 6
    UNREACHABLE = 7

    @property
    def label(self) -> str:
        """The lower-case name used in summaries and configs (``"feature_lost"``)."""
        return self.name.lower()

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    Outcome.CONVERGED: "the stop rule fired: d(T) (and θ) below threshold",
    Outcome.TIMEOUT: "not converged within the step limit",
    Outcome.FEATURE_LOST: "a feature went behind the camera or out of the image",
    Outcome.DEGENERATE: "the estimate was degenerate (singular system or non-finite estimate)",
    Outcome.NONFINITE: "the plant state became non-finite",
    Outcome.JOINT_LIMIT: "an arm joint hit its position limit",
    Outcome.SINGULAR: "the arm came too close to a kinematic singularity",
    Outcome.UNREACHABLE: "the arm cannot reach the start pose (its inverse kinematics failed)",
}

# Module-level aliases, so ``outcomes.CONVERGED`` reads as before.
CONVERGED = Outcome.CONVERGED
TIMEOUT = Outcome.TIMEOUT
FEATURE_LOST = Outcome.FEATURE_LOST
DEGENERATE = Outcome.DEGENERATE
NONFINITE = Outcome.NONFINITE
JOINT_LIMIT = Outcome.JOINT_LIMIT
SINGULAR = Outcome.SINGULAR
UNREACHABLE = Outcome.UNREACHABLE

#: labels indexed by code: ``NAMES[code]``
NAMES = tuple(o.label for o in Outcome)
