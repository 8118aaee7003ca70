"""Every numerical tolerance and default of gqjax, in one place, dtype-aware.

Tolerances are *relative*: the engine turns them into absolute numbers with the
grasp's wrench scale ``S`` (the largest norm among the contacts' axis wrenches
``[n_i, s (p_i - c) x n_i]``, or among the input wrenches for frame-free entry
points).  Every function here takes a dtype so that float32 (the default) and
float64 (``jax_enable_x64``) each get limits their arithmetic can honour.
"""

from __future__ import annotations

import numpy as np

# Relative stopping tolerance for smooth (exact-cone) wrench sets: the engine
# stops when ``upper - lower <= tol * max(|Q|, Q_FLOOR * S)``.  float32 cannot
# resolve much below 1e-5 of the wrench scale after the ~10 dot products a
# facet offset takes, so 1e-4 is its default; float64 defaults to 1e-7, which a
# few hundred hull-growth steps reach on m <= 6 contacts.
_SMOOTH_RTOL = {np.dtype(np.float32): 1e-4, np.dtype(np.float64): 1e-7}

# Below this fraction of the wrench scale a quality counts as "near zero": the
# relative tolerance is taken against Q_FLOOR * S instead of |Q|, so grasps at
# the force-closure boundary still terminate.  Matches the accuracy criterion of
# the engine's tests (relative to max(|Q|, 1e-3 S)).
Q_FLOOR = 1e-3

# Polytopes (linearized cones, point sets) are solved exactly: the engine stops
# when the support point is already a vertex of the inner polytope, or when it
# lies within a few ulps of the nearest facet.  64 eps covers the rounding of a
# 6-term dot product and of the facet normal built from 6 vertices.
_POLY_ULPS = 64.0

# A support point is "beyond" a facet (the facet is visible from it) only if it
# clears the facet hyperplane by this many ulps of S.  Smaller values let
# rounding noise mark near-coplanar facets visible and corrupt the hull's
# topology; larger ones leave slightly non-convex seams.  Qhull uses a similar
# premerge margin.
_VISIBLE_ULPS = 32.0

# A wrench set is "flat" (lower-dimensional) along a direction when its extent
# there is below this fraction of S.  Used when completing the initial simplex.
_FLAT_ULPS = 256.0

# Two support points closer than this (relative to S) are the same vertex; the
# hull-growth loop then stops instead of inserting a duplicate.
_DUPLICATE_ULPS = 16.0

# Gradients of exact cones use each touching disk's exact maximiser at u*
# (Danskin); a disk whose tangential projection on u* is below this fraction
# of its whole projection faces u* and is maximal everywhere, so its
# maximiser is arbitrary and the hull vertices' averaged coefficients are
# used instead.
EXACT_MAXIMISER_RTOL = 1e-6

# Iteration limits.  A polytope with n generators needs at most n insertions,
# so its default is derived from n; smooth sets use this fixed budget.
MAX_ITERS_SMOOTH = 160
MAX_DISTANCE_ITERS = 64

# Hull-growth capacity is derived from max_iters.  Measured on random sphere
# grasps (float64, m=4, mu=0.5): L1 k=8 peaks at 143 live facets (median),
# 422 (p99) within 16 insertions; exact L1 at tol 1e-4 at 377 / 2596 within
# 40.  16 facets per allowed insertion covers >= 99% of linearized grasps;
# the rest overflow, flag CAPACITY, and the driver re-solves just those rows
# with CAPACITY_GROWTH times larger buffers.
FACETS_PER_ITER = 16
FACETS_MIN = 64
# Largest horizon (new facets per insertion): a quarter of the facet buffer,
# capped.  Measured maxima: 120 (L1 k=8), 172 (L1 k=32), 334 (exact L1).
HORIZON_FRACTION = 4
HORIZON_MAX = 512
HORIZON_MIN = 32
# Hull growth runs the grasps that need it on parallel "lanes", refilled from
# a queue every LANE_REFILL steps, so a chunk's cost follows the mean
# iteration count instead of its slowest grasp.  A chunk of N grasps uses
# N // LANE_DIVISOR lanes (at least LANES_MIN, at most LANES_MAX): enough
# independent work to fill a GPU, few enough that each lane serves several
# grasps.  Small batches (CPU tests) get one lane per grasp.
LANE_DIVISOR = 8
LANES_MIN = 256
LANES_MAX = 1 << 15
LANE_REFILL = 4
# Retries of CAPACITY rows with larger buffers (concrete inputs only).
CAPACITY_GROWTH = 4
CAPACITY_RETRIES = 2
# Vertex indices are packed 4 to a uint32 key when matching ridges, so the
# vertex buffer holds at most 256 points.
VERTEX_MAX = 256

# Dimension of wrench space.
DIM = 6


def eps(dtype) -> float:
    """Machine epsilon of ``dtype``."""
    return float(np.finfo(np.dtype(dtype)).eps)


def smooth_rtol(dtype) -> float:
    """Default relative tolerance for exact (smooth) cones."""
    return _SMOOTH_RTOL.get(np.dtype(dtype), 1e-4)


def poly_rtol(dtype) -> float:
    """Relative tolerance under which a polytope's facet counts as final."""
    return _POLY_ULPS * eps(dtype)


def visible_rtol(dtype) -> float:
    """Relative margin a point must clear to see a facet."""
    return _VISIBLE_ULPS * eps(dtype)


def flat_rtol(dtype) -> float:
    """Relative extent under which a wrench set is flat along a direction."""
    return _FLAT_ULPS * eps(dtype)


def duplicate_rtol(dtype) -> float:
    """Relative distance under which two support points coincide."""
    return _DUPLICATE_ULPS * eps(dtype)


def facet_capacity(max_iters: int) -> int:
    """Facet-buffer size derived from the iteration limit."""
    return max(FACETS_MIN, 7 + FACETS_PER_ITER * int(max_iters))


def lane_count(n: int) -> int:
    """Hull-growth lanes for a chunk of ``n`` grasps."""
    if n <= LANES_MIN:
        return int(n)
    return int(min(max(LANES_MIN, n // LANE_DIVISOR), LANES_MAX))


def horizon_capacity(facets: int) -> int:
    """New-facet buffer size derived from the facet buffer."""
    return int(min(max(facets // HORIZON_FRACTION, HORIZON_MIN), HORIZON_MAX, facets))


def vertex_capacity(max_iters: int) -> int:
    """Vertex-buffer size: the 7 simplex vertices plus one per insertion."""
    return min(VERTEX_MAX, 8 + int(max_iters))



# --- CPU reference and Qhull baselines (host code) ---------------------------
# |Q| at or below REFERENCE_ZERO_ULPS_PER_DIM * d * eps * S counts as 0 (S =
# the largest input norm), and the baselines' Wolfe solver stops at this
# duality gap.  The same rule as the C++ reference (kernels/pqh.hpp,
# kDistUlpsPerDim; tests/test_reference.py pins them equal) so that both
# classify boundary grasps identically.
REFERENCE_ZERO_ULPS_PER_DIM = 64.0
# Wolfe's algorithm is finite; this cap (times n) only guards against
# rounding-induced cycling.
REFERENCE_WOLFE_ITERS_PER_POINT = 50
# Largest explicit Minkowski sum the reference enumerates (k**m points):
# beyond it the full hull is hours of CPU and memory-bound.
MINKOWSKI_MAX_POINTS = 2 ** 18
