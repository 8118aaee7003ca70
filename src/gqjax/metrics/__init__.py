"""Public quality metrics on top of the engine (pipeline stage 6).

One module per metric family, each calling :func:`gqjax.engine.solve`:

* :mod:`gqjax.metrics.gws` -- Ferrari-Canny over the grasp wrench space of
  contacts (:func:`~gqjax.metrics.gws.ferrari_canny`), point sets and
  Minkowski sums;
* :mod:`gqjax.metrics.object_wrench_space` -- seed 000's object wrench space
  and task-set quality (Q_OWS), ellipsoid task sets;
* :mod:`gqjax.metrics.classic` -- the classic grasp-matrix metrics;
* :mod:`gqjax.metrics.robust` -- quality under pose and friction noise;
* :mod:`gqjax.metrics.peers` -- Dex-Net's and GraspIt!'s conventions;
* :mod:`gqjax.metrics.registry` -- every public metric, for the registry test.

The top-level ``gqjax`` namespace re-exports the public functions.
"""
