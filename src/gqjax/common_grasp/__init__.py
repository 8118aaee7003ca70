"""Common-grasp search over a set of objects (seed 003: Sintov, Menassa & Shapiro, 3D-OCOG).

One gripper configuration (contact points and push directions relative to each
other) that grasps several objects: every object's force-closure grasps over
its ``k`` candidate contacts with quality ``>= Q_d`` become frame-invariant
feature vectors; a similarity join finds the ones the objects share, and a
minimum cover picks the configurations.

Submodules, one per stage of the paper:

* :mod:`.surface` -- objects, regions (forbidden / allowed, the mug's two
  regions), reduction of a mesh to k contacts with inward normals.
* :mod:`.combinations` -- the C(k, n) enumeration (device chunks) and the
  Theorem 3 / force-bound pre-filters.
* :mod:`.features` -- Algorithm 1's feature vectors (Eqs. 15-26).
* :mod:`.join` -- IsSimilar (Eqs. 27-28), JoinFCGS and InsertToZ
  (Algorithms 4-6).
* :mod:`.classification` -- Algorithm 7's minimum cover.
* :mod:`.ocog` -- Algorithm 8 end to end: :func:`search`.
"""

from gqjax.common_grasp.classification import Cover, classify
from gqjax.common_grasp.features import feature_dim
from gqjax.common_grasp.join import Tolerances, is_similar
from gqjax.common_grasp.ocog import (CommonGraspResult, ObjectGraspSet, search,
                                       seed_model)
from gqjax.common_grasp.regions import Box, GraspObject, HalfSpace, Sphere, regions_of

__all__ = [
    "Box",
    "CommonGraspResult",
    "Cover",
    "GraspObject",
    "HalfSpace",
    "ObjectGraspSet",
    "Sphere",
    "Tolerances",
    "classify",
    "feature_dim",
    "is_similar",
    "regions_of",
    "search",
    "seed_model",
]
