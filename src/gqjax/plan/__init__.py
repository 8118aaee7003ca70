"""Differentiable grasp planners on top of the certified quality.

* :func:`plan_contacts` -- fingertip contacts moving freely on the surface
  (:mod:`gqjax.plan.contact_planner`);
* :func:`plan_hand` -- a MuJoCo MJCF hand driven through MJX forward
  kinematics (:mod:`gqjax.plan.hand_planner`; :func:`penetration_tolerance`
  says how deep its links may sink in a valid grasp);
* :func:`sample_closed_hands` -- the hand planner's random baseline: random
  wrist poses with the fingers closed to first contact (GraspIt!'s
  autoGrasp; :mod:`gqjax.plan.hand_sampling`).

Both ascend the engine's signed Ferrari-Canny quality, all seeds in one
batch: the contact planner by default with a bundle trust-region ascent and
restarts (:mod:`gqjax.plan.ascent`, contacts projected onto nearby faces by
:mod:`gqjax.plan.local_surface`), returning distinct grasps certified under
the caller's model; the hand planner (and ``plan_contacts(method="adam")``)
with optax's Adam.
"""

from gqjax.plan.contact_planner import (DISTINCT_TOL_REL, PlanResult, distinct_grasps,
                                        grasp_distance, plan_contacts)
from gqjax.plan.hand_planner import HandPlanResult, penetration_tolerance, plan_hand
from gqjax.plan.hand_sampling import ClosedHandGrasps, sample_closed_hands

__all__ = [
    "ClosedHandGrasps",
    "DISTINCT_TOL_REL",
    "HandPlanResult",
    "PlanResult",
    "distinct_grasps",
    "grasp_distance",
    "penetration_tolerance",
    "plan_contacts",
    "plan_hand",
    "sample_closed_hands",
]
