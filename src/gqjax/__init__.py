"""gqjax: batched, differentiable, certified grasp-quality metrics in JAX.

The public API.  Pipeline (docs/architecture.md): mesh (:mod:`gqjax.geometry`)
-> contacts -> wrench model (:mod:`gqjax.wrench`) -> support oracle
(:mod:`gqjax.wrench.support`) -> engine (:mod:`gqjax.engine`, its front door
:func:`gqjax.engine.solve`) -> :class:`Quality` -> metrics
(:mod:`gqjax.metrics`) -> planner (:mod:`gqjax.plan`), physics validation
(:mod:`gqjax.validate`), common-grasp search (:mod:`gqjax.common_grasp`).
"""

from gqjax._version import __version__
from gqjax.wrench.model import GraspModel, tangent_frame
from gqjax.engine import Config, Quality, Status
from gqjax.wrench.cones import contact_wrench_sets
from gqjax.metrics.gws import ferrari_canny, minkowski_quality, point_set_quality
from gqjax.metrics.object_wrench_space import ellipsoid_task_quality, object_wrench_space, ows_quality
from gqjax.metrics.robust import robust_quality
from gqjax.metrics import classic

__all__ = [
    "__version__",
    "classic",
    "ellipsoid_task_quality",
    "object_wrench_space",
    "ows_quality",
    "robust_quality",
    "Config",
    "GraspModel",
    "Quality",
    "Status",
    "contact_wrench_sets",
    "ferrari_canny",
    "minkowski_quality",
    "point_set_quality",
    "tangent_frame",
]
