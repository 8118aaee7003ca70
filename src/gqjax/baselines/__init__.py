"""Baselines the engine is checked against (never called by the engine).

* :mod:`gqjax.baselines.reference` -- the exact C++ partial quickhull
  (seed 000, kernels/) and its full-hull mode; public as :mod:`gqjax.reference`;
* :mod:`gqjax.baselines.qhull` -- scipy Qhull plus an exact min-norm point;
* :mod:`gqjax.baselines.continuous_boundary` -- seed 002's own method
  (continuous-boundary L-inf), a baseline, not a model.
"""
