"""Differentiable grasp planners on top of the certified quality.

* :func:`plan_contacts` -- fingertip contacts moving freely on the surface
  (:mod:`gqjax.plan.contact_planner`);
* :func:`plan_hand` -- a MuJoCo MJCF hand driven through MJX forward
  kinematics (:mod:`gqjax.plan.hand_planner`).

Both ascend the engine's signed Ferrari-Canny quality, all seeds in one
batch: the contact planner by default with a bundle trust-region ascent and
restarts (:mod:`gqjax.plan.ascent`, contacts projected onto nearby faces by
:mod:`gqjax.plan.local_surface`), returning distinct grasps certified under
the caller's model; the hand planner (and ``plan_contacts(method="adam")``)
with optax's Adam.
"""

from gqjax.plan.contact_planner import (DISTINCT_TOL_REL, PlanResult, distinct_grasps,
                                        grasp_distance, plan_contacts)
from gqjax.plan.hand_planner import HandPlanResult, plan_hand

__all__ = [
    "DISTINCT_TOL_REL",
    "HandPlanResult",
    "PlanResult",
    "distinct_grasps",
    "grasp_distance",
    "plan_contacts",
    "plan_hand",
]
