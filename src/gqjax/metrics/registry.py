"""Every public metric, with the kind of input it takes.

Used by the registry test (tests/test_registry.py), which runs each entry
under jit, vmap, grad and float64, and by anyone who wants to iterate over
the metrics (e.g. the metric-versus-simulation report).  A new public metric
is added here, or the registry test fails on it.
"""

from __future__ import annotations

from typing import Callable, NamedTuple


class MetricSpec(NamedTuple):
    """A public metric.

    Attributes:
      fn: the public function.
      inputs: ``"contacts"`` (points, normals, model, ...), ``"wrenches"``
        ((..., n, 6) point sets) or ``"sets"`` ((..., m, k, 6) per-contact sets).
      returns_quality: True if it returns a :class:`gqjax.Quality`
        (its ``value`` is the differentiable output), False for an array.
      needs: extra required argument (``"task_vertices"``, ``"A"``, ``"key"``) or None.
    """

    fn: Callable
    inputs: str
    returns_quality: bool
    needs: str | None = None


def metrics() -> dict:
    """Name -> :class:`MetricSpec` of every public metric."""
    from gqjax.metrics import classic, gws
    from gqjax.metrics import object_wrench_space as ows

    return {
        "ferrari_canny": MetricSpec(gws.ferrari_canny, "contacts", True),
        "point_set_quality": MetricSpec(gws.point_set_quality, "wrenches", True),
        "minkowski_quality": MetricSpec(gws.minkowski_quality, "sets", True),
        "ows_quality": MetricSpec(ows.ows_quality, "contacts", True, "task_vertices"),
        "ellipsoid_task_quality": MetricSpec(ows.ellipsoid_task_quality, "contacts", True, "A"),
        "min_singular_value": MetricSpec(classic.min_singular_value, "contacts", False),
        "isotropy_index": MetricSpec(classic.isotropy_index, "contacts", False),
        "grasp_polygon_area": MetricSpec(classic.grasp_polygon_area, "points", False),
        "contact_centroid_distance": MetricSpec(classic.contact_centroid_distance,
                                                "points_model", False),
    }
