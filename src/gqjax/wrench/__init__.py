"""The wrench model: from contacts to the grasp wrench space's support oracle.

Pipeline stage 2 of ``mesh -> contacts -> wrench model -> support oracle ->
engine`` (docs/architecture.md):

* :mod:`gqjax.wrench.model` -- :class:`GraspModel` (friction, cone, norm,
  torque scale, soft finger, tangent frame) and :func:`tangent_frame`;
* :mod:`gqjax.wrench.cones` -- per-contact wrench bases and the primitive
  wrenches of linearized cones (:func:`contact_wrench_sets`);
* :mod:`gqjax.wrench.support` -- the support oracles the engine calls;
* :mod:`gqjax.wrench.checks` -- argument checks shared by the metrics.
"""

from gqjax.wrench.model import GraspModel, tangent_frame
from gqjax.wrench.cones import contact_wrench_sets

__all__ = ["GraspModel", "contact_wrench_sets", "tangent_frame"]
