"""gqjax: batched, differentiable, certified grasp-quality metrics in JAX.

Pipeline: contacts -> wrench model (:mod:`gqjax.wrench`) -> support functions
(:mod:`gqjax.support`) -> distance (:mod:`gqjax.distance`) -> hull growth
(:mod:`gqjax.hull_growth`) -> :class:`Quality` (:mod:`gqjax.quality`) ->
metrics (:mod:`gqjax.metrics`) -> planner (:mod:`gqjax.plan`).
"""

from gqjax._version import __version__
from gqjax.model import GraspModel, tangent_frame
from gqjax.engine import Config, Quality, Status
from gqjax.wrench import contact_wrench_sets
from gqjax.metrics import ferrari_canny, minkowski_quality, point_set_quality
from gqjax.object_wrench_space import ellipsoid_task_quality, object_wrench_space, ows_quality
from gqjax.robust import robust_quality
from gqjax import classic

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
