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
# N // LANE_DIVISOR lanes (at least LANES_MIN, at most LANES_MAX); small
# batches get one lane per grasp.  Every lane pays each step over its full
# buffers whether it is busy or idle, and the device trace shows the GPU
# busy 90-97% of the time, so a step is bandwidth-bound, not launch-bound:
# more lanes than that only add idle work.  On one H100 (float32, 65536 box
# grasps, benchmarks/results/engine_profile_{l1,exact}.json), 2048 lanes beat
# 8192 (the earlier N // 8) by 5% for L1 k=8 and 1.5x for exact L1, and
# 32768 lanes lost 2.4x / 3.4x.
LANE_DIVISOR = 32
LANES_MIN = 256
LANES_MAX = 2048
# A CPU gains little from many lanes (they share a few SIMD units), while
# every lane pays each step until the slowest grasp of its round is done, so
# CPUs get far fewer: N // CPU_LANE_DIVISOR, at least CPU_LANES_MIN.
# benchmarks/bench_lanes.py on the 2-core dev box (float64, results/lanes.json):
# 256 random L1 point sets (up to 192 points) run in 2.1 s on the CPU default
# (16 lanes; 4-16 lanes are within 15%) against 9.5 s on 256, the
# accelerator rule's count; 1024 sphere grasps (m=4, k=8) in 3.1 s on 64
# lanes against 4.5 s on 256 (16 lanes: 2.4 s, 4 lanes: 4.4 s).
CPU_LANE_DIVISOR = 16
CPU_LANES_MIN = 16
LANE_REFILL = 4
# Retries of CAPACITY rows with larger buffers (concrete inputs only).
CAPACITY_GROWTH = 4
CAPACITY_RETRIES = 2
# Largest vertex buffer (the 7 simplex vertices plus one per insertion), so
# max_iters <= 248.  Vertex ids are int32 in both backends; the cap bounds a
# grasp's working set, since the facet buffer derived from max_iters grows
# with it (benchmarks/results/engine_statuses.json, "buffer_peaks": the
# default exact-cone buffers hold 168 vertices).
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


def lane_count(n: int, platform: str = "gpu") -> int:
    """Hull-growth lanes for a chunk of ``n`` grasps on ``platform``
    (``jax.default_backend()``: "cpu", "gpu", "tpu", ...)."""
    if platform == "cpu":
        return int(min(n, max(CPU_LANES_MIN, n // CPU_LANE_DIVISOR), LANES_MAX))
    if n <= LANES_MIN:
        return int(n)
    return int(min(max(LANES_MIN, n // LANE_DIVISOR), LANES_MAX))


def horizon_capacity(facets: int) -> int:
    """New-facet buffer size derived from the facet buffer."""
    return int(min(max(facets // HORIZON_FRACTION, HORIZON_MIN), HORIZON_MAX, facets))


def vertex_capacity(max_iters: int) -> int:
    """Vertex-buffer size: the 7 simplex vertices plus one per insertion."""
    return min(VERTEX_MAX, 8 + int(max_iters))



# --- Compiled engine (kernels/engine/solver.hpp, gqjax.engine.ffi) ----------
# The compiled solver computes in float64 whatever the input dtype; these
# margins are in float64 ulps of the grasp's wrench scale S unless named
# "_IN" (ulps of the INPUT dtype).
# A gap at or below GAP_FLOOR_ULPS counts as closed (CONVERGED): a facet
# offset takes ~10 dot products over ~7 rounded vertices, and an insertion
# accepted under the visibility margin moves the surface by up to
# VISIBLE_ULPS_64; 1024 ulps (2.3e-13 S) clears both with margin (the
# JAX engine's 64 ulps flagged converged rows with 4e-14 gaps DEGENERATE).
GAP_FLOOR_ULPS_64 = 1024.0
# |x| of the distance phase below this: the origin is in W.
ZERO_ULPS_64 = 64.0
# A support point sees a facet only if it clears its plane by this much;
# insertion retries with 8x, 64x, 0 and -1x this margin when its checks fail.
VISIBLE_ULPS_64 = 64.0
# Two support points closer than this are one vertex.
DUPLICATE_ULPS_64 = 16.0
# W is flat along a direction whose extent is below this many input ulps of
# S: float32 input rounds an exactly flat set to a width of a few ulps.
FLAT_ULPS_IN = 256.0
# |Q| within this many input ulps of S (or the gap floor, if larger) is on
# W's boundary to the input's precision: flagged BOUNDARY, neither force
# closure nor not.  Input rounding moves Q by about 1-4 ulps of S.
BOUNDARY_ULPS_IN = 8.0
# Buffers of the compiled solver on the CPU: each thread owns one workspace,
# so they can be generous (about 120 B a facet: 16384 facets are 2 MB).
# Exact L1 cones at float64's default tol (1e-7) peak near 2600 live facets
# and 600 new facets an insertion on random m=4 grasps, past the JAX
# engine's lane buffers (capacity re-solves); the compiled default is sized
# so that they fit.  Config(capacity=...) can only raise them.
FFI_FACETS_PER_ITER = 64
FFI_FACETS_MAX = 1 << 16
FFI_HORIZON_MAX = 4096
# The same three margins in ulps of a float32 INPUT (for float64 input they
# fall below the float64 ones): float32 rounding moves each contact's
# cocircular rim points a few float32 ulps off their common 2-flat, so
# near-coplanar facets are up to ~0.1 ulp apart; a margin of 1/4 ulp treats them as
# coplanar (as exact arithmetic on the unrounded input would) and insertions
# keep succeeding, and the gap floor (1/2 ulp, 6e-8 S) keeps float32 values
# within 1e-4 of float64 relative to max(|Q|, 1e-3 S).
GAP_FLOOR_ULPS_IN = 0.5
VISIBLE_ULPS_IN = 0.25
DUPLICATE_ULPS_IN = 0.25
# Rounding floor of a non-force-closure gap of the plain Wolfe iteration, in
# float64 ulps of S^2 / |x| (|x| = the distance of the origin from W): x is
# a sum of points of norm S, so the separating direction -x / |x| is only
# known to eps S / |x| in angle and the upper bound h_W(u) to about
# eps S^2 / |x| (measured: the plain iteration stalls at 0.45-0.5 of that on
# the near-boundary grasps of the shared meshes).  The compiled engine's
# distance phase stops its plain mode there and settles the corral
# (kernels/engine/solver.hpp: x to full relative precision, then Wolfe on
# settled points down to the ordinary tolerance), because at |x| ~ 1e-8 S
# this floor is ~1e-7 S and hid wrong faces and bounds straddling zero.
# The floor now decides CONVERGED only where settling fails (a numerically
# singular corral, a rounding-level step, the iteration limit), and those
# rows are counted (Solution.diagnostics["direction_floor"]); 16 leaves a
# 30x margin over the measured stall.
DIRECTION_ULPS_64 = 16.0
# Contacts per grasp / summands per Minkowski sum the compiled oracles hold
# (fixed local arrays in kernels/engine/support.hpp).
FFI_MAX_CONTACTS = 16
FFI_MAX_SUMMANDS = 64


def ffi_buffers(max_iters: int, facets: int, horizon: int, visible: int, *,
                per_iter: int = FFI_FACETS_PER_ITER, horizon_max: int = FFI_HORIZON_MAX):
    """Compiled-solver buffers ``(facets, horizon, visible)``: the config's,
    raised to the compiled defaults (``per_iter`` facets an insertion, at
    most FFI_FACETS_MAX; a quarter of that for the horizon, at most
    ``horizon_max``)."""
    f = max(int(facets), min(per_iter * int(max_iters), FFI_FACETS_MAX))
    h = max(int(horizon), min(f // 4, horizon_max))
    return f, min(h, f), min(max(int(visible), h), f)


def gap_floor(scale: float = 1.0) -> float:
    """Rounding floor of a gap in the compiled engine (absolute, for S = scale)."""
    return GAP_FLOOR_ULPS_64 * eps(np.float64) * scale


def boundary_rtol(dtype) -> float:
    """Relative half-width of the BOUNDARY band for input ``dtype``."""
    return BOUNDARY_ULPS_IN * eps(dtype)


# --- CPU reference and Qhull baselines (host code) ---------------------------
# |Q| at or below REFERENCE_ZERO_ULPS_PER_DIM * d * eps * S counts as 0 (S =
# the largest input norm), and the baselines' float Wolfe phase stops at this
# duality gap; the numpy solver then finishes in exact arithmetic and the
# C++ one on refined points down to this gap (min_norm_point.hpp: the plain
# phase's x is only accurate to eps * S, too coarse near the boundary).  The
# same rule as the C++ reference (kernels/pqh.hpp, kDistUlpsPerDim;
# tests/test_reference.py pins them equal) so that both classify boundary
# grasps identically.
REFERENCE_ZERO_ULPS_PER_DIM = 64.0
# Wolfe's algorithm is finite; this cap (times n) only guards against
# rounding-induced cycling.
REFERENCE_WOLFE_ITERS_PER_POINT = 50
# Largest explicit Minkowski sum the reference enumerates (k**m points):
# beyond it the full hull is hours of CPU and memory-bound.
MINKOWSKI_MAX_POINTS = 2 ** 18


# --- Host-side float64 guards (numpy code in several modules) ----------------
# Floor for a divisor or a scale in host (numpy float64) code: far below any
# real magnitude, so it only matters for an all-zero input, where it turns
# 0 / 0 into 0 (and a relative threshold of 0 into a positive one) instead of
# NaN.  Host code is always float64, so one value serves everywhere.
HOST_TINY = 1e-300


# --- Mesh surface (gqjax.geometry.surface) --------------------------------------------
# Faces whose area is below this fraction of size**2 are dropped on the host:
# they carry no surface and their plane normal is undefined.  (cereal.stl and
# milk.stl have exactly-zero-area faces.)
DEGENERATE_AREA_REL = 1e-12
# Default crease angle for normal smoothing (degrees): the boxes and cylinders
# in ../shared/meshes have 90 degree creases, tessellated curved surfaces bend
# by well under 30 degrees per edge.
CREASE_ANGLE_DEG = 35.0
# Near the surface the crease-turning normal fades out over this distance
# (fraction of the size): at d -> 0 the offset direction is undefined.
CREASE_BLEND_REL = 0.01
# Winding-number threshold of the inside test: the generalised winding number
# is about 1 inside and 0 outside, so halfway is the least sensitive to the
# smooth in-between values near holes of open meshes.
INSIDE_WINDING = 0.5


# --- Contact planner (gqjax.plan.contact_planner) ----------------------------
# A returned grasp counts as feasible when its constraints hold to this
# fraction (of d_min for separation, of the size for forbidden zones): the
# exact penalties leave violations of the order of the last steps' length.
FEASIBILITY_SLACK_REL = 0.02
# Two grasps are the same grasp when, for the best matching of their contacts,
# every contact moved less than this fraction of the object size.
DISTINCT_TOL_REL = 0.05
# distinct_grasps' centroid prefilter queries a radius this much (relative)
# above tol, so rounding of the centroid distance can never drop a pair whose
# contact distance is exactly tol (the prefilter must stay exact).
DEDUP_RADIUS_SLACK_REL = 1e-12


# --- Hand planner (gqjax.plan.hand_planner) ----------------------------------
# A fingertip touches when |d - r| <= CONTACT_TOL_REL * size.  A collision
# sphere may sink PENETRATION_TOL_RADIUS_REL of the hand's smallest collision
# radius into the object before the grasp is flagged (not valid): 0.8 mm for
# the built-in hand.  It belongs to the hand, not the object, because a
# penetration is a physical length of the hand's links (a fixed hand on a
# large object must not be allowed to sink deeper); a tenth of a link's
# radius is below the sphere chain's own dip between spheres (up to 13 %,
# gqjax.hands.loader.SPHERE_SPACING_REL).  The returned grasps are checked
# with the exact distance (the grid, which the ascent follows, misses depth
# near edges by a fraction of a cell); the planner's penetration penalty
# itself starts at zero depth.
CONTACT_TOL_REL = 0.02
PENETRATION_TOL_RADIUS_REL = 0.1
# The exact final depth check runs this many seeds at a time: each sphere
# against every face is (K, F) triangle candidates per seed.
EXACT_DEPTH_BATCH = 16
# Joint-limit (and tendon-limit) violations below this fraction of the range
# count as inside: the final evaluation clips the joints to their limits, so
# only rounding is left to tolerate there; tendon limits are not clipped and
# must hold to the same fraction.
LIMIT_TOL_REL = 1e-6
# Two unit vectors with cosine below -1 + ANTIPARALLEL_TOL are treated as
# opposite when building the rotation between them: the general formula
# divides by 1 + cos, which is pure rounding there.
ANTIPARALLEL_TOL = 1e-12
# A seed's approach axis (inward normal plus the unit direction to the centre)
# shorter than this has no direction (the two cancel); the normal alone is
# used instead.  Both terms are unit vectors, so this is far below any real
# length.
INIT_APPROACH_MIN = 1e-9
# A seed's grasp centre is offset inward by INIT_DEPTH_RANGE times the
# distance from its sampled surface point to the object centre, that distance
# floored at this fraction of the object size: a sample at (or next to) the
# centre still gets a non-zero offset.
INIT_DEPTH_MIN_REL = 1e-3

# --- Random closed hands (gqjax.plan.hand_sampling) ----------------------------
# Closing a finger (and backing the open hand out of the object) scans its one
# parameter at CLOSE_COARSE_STEPS evenly spaced values, then bisects the first
# interval where contact begins CLOSE_BISECT_STEPS times.  A fingertip of the
# built-in 3-finger hand sweeps about 0.19 m over its closing range, so 32
# values are ~6 mm apart (thinner walls than that could be crossed between two
# values; the validity test still flags the penetration), and 20 bisections
# leave 6 mm / 2^20 = 6 nm -- far below the touch tolerance
# (CONTACT_TOL_REL * size, 0.47 mm on the 23 mm lemon).
CLOSE_COARSE_STEPS = 32
CLOSE_BISECT_STEPS = 20
# The open hand is backed out along its approach axis by at most this many
# object sizes (size: the largest vertex distance from the centre).  Along any
# line a point leaves the object's bounding sphere within 2 sizes, so a
# collision sphere leaves within 2 sizes plus its radius; 4 leave room for
# spheres up to 2 sizes wide.  A sample still in contact there is closed from
# there (``retreat`` at the maximum); the validity test flags it if a sphere
# sits deeper than the penetration tolerance.
CLOSE_RETREAT_MAX_REL = 4.0


# --- Hand loading (gqjax.hands.loader) ---------------------------------------
# When the approach axis is guessed from the mid-range fingertips, a mean tip
# position closer than this (m) to the hand origin gives no direction, and +z
# is used instead.  Hand models are centimetres across, so real tips are
# orders of magnitude farther.
APPROACH_GUESS_MIN = 1e-9


# --- Physics validation (gqjax.sim.validate) -------------------------------------
# Shortest normal (or wrist quaternion) accepted as a direction (shorter: a
# "zero normal" error).  Checked on the host in float64 before normalising:
# it only catches zero vectors, any real input clears it by far.
NORMAL_MIN = 1e-12
# Shortest lever (m, or 1 for slides) for which a joint counts as moving a
# fingertip; joints below it get the hand's largest lever for their gain.
LEVER_MIN = 1e-9


# --- Classic quality measures (gqjax.metrics.classic) --------------------------------
# Relative tolerance of the grasp polygon's hull-edge test (a cross product,
# i.e. an area, relative to the squared extent of the projected points):
# points within it of a line count as collinear, points within its square
# root (relative to the extent) of each other as one point.
POLYGON_RTOL = 1e-12
# Singular values of the centred generator matrix below this times its
# largest entry count as zero in gws_volume: W is then flat (volume 0), and
# Qhull would fail or return a sliver's rounding-level volume.
FLAT_RANK_RTOL = 1e-12


# --- Robust quality (gqjax.metrics.robust) -------------------------------------------
# Perturbed friction coefficients are clipped to this floor: a Gaussian draw
# can be <= 0, which the engine rejects as invalid input.  With Dex-Net's
# mu = 0.5, sigma = 0.1 a draw below the floor has probability ~3e-7.
FRICTION_FLOOR = 1e-3


# --- Continuous-boundary baseline (gqjax.baselines.continuous_boundary) ----------------
# Brent tolerance on theta_1 (radians) when refining the profile solver's best
# grid minima: far below the 0.5 degree grid, so the refined minimum is the
# basin's, not the grid's.
THETA_XTOL = 1e-10
# Eq. (20)/(28) divide by the (3,2) entry of M_i; below this (relative to the
# largest entry of M_i) the division is replaced by +-RATIO_GUARD and the
# result carries a warning.  Symmetric grasps hit it (e.g. n_i = -n_1).
RATIO_GUARD = 1e-12
# SLSQP's (absolute) ftol for all sub-problems: the objectives are O(1) after
# rescaling, so this runs SLSQP to float64 rounding.
SLSQP_FTOL = 1e-15
# An SOCP (Eqs. 37/38) counts as solved when its duality gap is below this
# fraction of the scaled problem's unit (lb sigma)^2; SLSQP's own flag is
# unreliable at zero-residual optima ("positive directional derivative").
SOCP_GAP_RTOL = 1e-10
# Nelder-Mead tolerances of cartesian_product_q's sphere search (chart
# coordinates, O(1) support values): tight enough for the ~1e-9 relative
# accuracy its docstring states.
SPHERE_XATOL = 1e-11
SPHERE_FATOL = 1e-15
# Singular values below this fraction of the largest count as zero when the
# Qhull baseline finds the dimension of a (partial) Minkowski sum.
HULL_RANK_RTOL = 1e-10


# --- Common-grasp search (gqjax.common_grasp) --------------------------------
# Rounding slack of the Theorem 3 / force-bound filters, in ulps of the dtype:
# a grasp is rejected only when it fails the condition by more than this, so
# rounding can only keep a grasp (the safe side), never drop a force-closure
# one.
FILTER_SLACK_ULPS = 1024.0
# Tips of three unit normals closer to collinear than this (|cross| of the
# tip edges) define no plane; such a triplet is treated as passing Lemma 2.
DEGENERATE_TIPS = 1e-9
# A triangle whose doubled area is below this fraction of its longest edge
# squared is degenerate (collinear contacts): it has no normal, and a grasp
# whose base triangle is degenerate gets no feature vector.
FEATURE_DEGENERATE_AREA_RTOL = 1e-7
# IsSimilar defaults (Eqs. 27-28, Section 7.1 of seed 003): edges may extend
# by at most 4 %, and respective normals differ by at most 2 alpha atan(mu)
# with the paper's safety factor alpha = 0.5.
SIMILAR_EDGE_TOL = 0.04
SIMILAR_ALPHA = 0.5
# Slack of the IsSimilar comparisons on embedded (tolerance-scaled) vectors:
# a pair exactly at a tolerance (a grasp compared with itself after rounding)
# must pass.
SIMILAR_SLACK = 1e-9
# Absolute slack (radians) of Eq. 28's normal-angle test, for the same
# reason: a pair exactly at the angle limit must pass despite the rounding of
# the dot product and the arc cosine.
SIMILAR_ANGLE_SLACK = 1e-9
# Tie tolerance of the canonical feature order, in ulps of the dtype: equal
# longest edges (or areas, or base angles) "within the floating point error"
# give one feature vector per tied order (Section 4.1).
TIE_ULPS = 64.0


# --- Command line and mesh checks (gqjax.cli.app, gqjax.geometry.mesh, gqjax.runtime) --
# Plausible object sizes (largest bounding-box extent, metres) for a robot
# grasp.  Outside this range the mesh is most likely in other units (a 2 m
# "bunny" is a 20 cm one in centimetres read as metres): a warning names the
# likely unit, nothing is rescaled without --units/--scale.
MESH_EXTENT_MIN = 0.01
MESH_EXTENT_MAX = 1.0
# A mesh whose centred vertices have fewer than 2 singular values above this
# fraction of the largest is collinear (or a point): it has no surface to
# touch, so every command refuses it.
MESH_RANK_RTOL = 1e-9
# A grasp-file contact farther than this fraction of the mesh's largest
# extent from the surface is "off the surface" (wrong units, wrong frame or
# wrong mesh).  2 %: planned contacts are projections (distance ~1e-7), a
# hand-measured contact on a 10 cm part may be a millimetre off.
SURFACE_DISTANCE_TOL_REL = 0.02
# Memory checks before heavy work: a request is refused when its estimate
# exceeds this fraction of the memory available (the rest is for XLA's
# temporaries, the Python process and the other programs on the machine).
MEMORY_FRACTION = 0.8
# Working-set estimates per item (bytes), for the memory check only.
# Planner seed: the engine's per-grasp solver state for exact cones at the
# default buffers (1.6 MiB by the driver's own state estimate, m = 3,
# float32), kept alive for every seed at once (the planner does not chunk),
# about twice over with the optimiser step's temporaries and history.
PLAN_BYTES_PER_SEED = 4 * 2**20
# bench grasp: the host-side random inputs and their device copies
# (points, normals, mask, friction, results; float64), the solver itself
# runs in chunks.
BENCH_BYTES_PER_GRASP = 400
# OWS wrench point: 6 float64 coordinates plus Qhull's facets around it in
# 6-D (several facets per input point).
OWS_BYTES_PER_POINT = 2048
# Common-grasp candidate: the n finger indices of one enumerated candidate
# (int32 each) plus its float64 quality, in the registry of one object; the
# check bounds the case where every one of the C(k, n) candidates is kept.
COMMON_GRASP_BYTES_PER_FINGER = 4
COMMON_GRASP_BYTES_PER_CANDIDATE = 8


# --- Peer conventions (gqjax.wrench.model frames, gqjax.metrics.peers) ----------------------
# These reproduce other tools' published rules; they are the peers' numbers,
# not gqjax tolerances.
# Dex-Net (grasping/contacts.py, quality.py; quality config of Dex-Net 2.0):
# tangent t1 = the best of this many sampled angles on the tangent circle.
DEXNET_TANGENT_SAMPLES = 1000
# Its force-closure test: the regularised min-norm point of all the grasp
# matrix's columns must be at most DEXNET_WRENCH_NORM_THRESH from the origin
# (absolute, in the scaled wrench units) and more than DEXNET_MIN_SUPPORT
# (= 6 - 1) of its convex weights must exceed DEXNET_WEIGHT_THRESH;
# DEXNET_REGULARIZER * I is added to every Gram matrix of its QPs (so its
# values are sqrt(|G v|^2 + 1e-10 |v|^2), not |G v|).  Otherwise 0.0.
DEXNET_WRENCH_NORM_THRESH = 1e-3
DEXNET_WEIGHT_THRESH = 1e-4
DEXNET_MIN_SUPPORT = 5
DEXNET_REGULARIZER = 1e-10
DEXNET_NOT_FORCE_CLOSURE = 0.0
# The peers' contacts carry unit normals and use them as given; the presets
# do the same for a normal whose length is 1 to within this, and normalise
# any other.  Renormalising an already-unit normal moves it by an ulp (a third
# of float64 unit normals, every float32-rounded one, as STL files store them,
# by ~1e-8), and that can flip Qhull's triangulation on the boundary.
PEER_UNIT_NORMAL_TOL = 1e-6
# GraspIt! (contact frame, QualEpsilon): n counts as parallel to e_x, and the
# frame switches to n x e_z, when |n x e_x| is at most this.
GRASPIT_PARALLEL_TOL = 1e-12
GRASPIT_NOT_FORCE_CLOSURE = -1.0
# GraspIt! runs Qhull with joggle (QJ) and keeps its facets' planes (Pp
# silences the precision warnings joggle makes moot).  Qhull's joggle seed is
# fixed unless QR is given, so the joggled hull is reproducible.
GRASPIT_QHULL_OPTIONS = "QJ Pp"
# The nearest facet's vertices (gqjax.metrics.peers, Dex-Net's value): the points
# whose support value in the weakest direction is within this fraction of S
# of the maximum.  Far below any real gap between a facet's vertices and the
# next point of a random grasp, far above the float64 rounding of u.w.
PEER_FACE_RTOL = 1e-10
# Dex-Net's value: above this fraction of S the origin is clearly inside and
# the nearest facet's QP comes from gqjax's weakest direction; at or below it
# (the boundary, where Dex-Net's number is set by Qhull's triangulation) the
# facet QPs run over Qhull's simplices.
PEER_BOUNDARY_RTOL = 1e-9
# Affine rank test standing in for "Qhull fails" (flat wrench set): singular
# values of the centred wrenches below this fraction of the largest count as 0.
PEER_FLAT_RTOL = 1e-12
# Wolfe's minimum-norm-point iterations for Dex-Net's QPs (host code); the
# algorithm is finite, this only bounds a cycling corner case.
PEER_QP_MAX_ITERS = 500


# ---------------------------------------------------------------------------
# Compiled engine on CUDA (kernels/engine/ffi_cuda.cu)
# ---------------------------------------------------------------------------
# Workspace budget of one CUDA solve, in MiB: the persistent grid keeps
# min(resident threads, budget / Workspace::bytes) grasps in flight, whatever
# the batch.  ~33k threads are resident on an H100 at the kernel's register
# use; at the default buffers of an L1 m=4 k=8 grasp (~0.4 MB) 4 GiB holds
# ~10k of them.  Taken from the memory JAX reserved (XLA's allocator).
FFI_GPU_SCRATCH_MIB = 16384
# ... and at most this fraction of the memory JAX reserved on the device.
FFI_GPU_SCRATCH_FRACTION = 0.25
# Lean buffers on the GPU, where workspace bytes decide how many grasps are
# in flight: measured peaks on 512 random float32 box and bottle-mesh grasps
# (benchmarks/README.md) were 300 live facets for L1 m=4 k=8 (buffer 512),
# 790 for k=32 (2048), 2415 for exact L1 m=4 at tol 1e-4 (2560); exact
# L-inf m=5 reached 4304-9976 on a few rows, which re-solve with grown
# buffers (CAPACITY).  Results do not depend on buffer sizes, so CPU and GPU
# agree row for row.
FFI_GPU_FACETS_PER_ITER = 16
# The CUDA workspace layout: "soa" (structure of arrays across the grasps in
# flight: a warp's loads of one element coalesce) or "contiguous" (one block
# per grasp: a thread's facets share cache lines).  A runtime parameter.
FFI_GPU_LAYOUT = "soa"
FFI_GPU_HORIZON_MAX = 1024


# --- Validation protocol (gqjax.sim.validate, issue 24) --------------------------
# The simulated disturbance test's protocol.  Every value reaches
# ValidationResult.settings and the CLI's printout; none is fitted to a grasp
# metric (the calibration grasps of tests/test_validate.py are textbook
# cases: an antipodal pinch, the regular tetrahedron, a one-hemisphere grasp
# and a grasp below its needed friction).
# Gravity magnitude turning weights into forces (m/s^2).
VALIDATE_GRAVITY = 9.81
# Disturbance: a constant force of this many object weights (m g) on the
# centre of mass, along +x, -x, +y, -y, +z, -z in turn (DexGraspNet, Get a
# Grip: "gravity along six directions"); the model has no gravity of its own.
VALIDATE_DISTURBANCE_RATIO = 1.0
# Squeeze: the strongest finger presses with this many object weights; the
# balanced squeeze's other fingers press with less, the equal squeeze's with
# the same.
VALIDATE_SQUEEZE_RATIO = 3.0
# Time line: step (s), squeeze steps (no load), disturbance steps (loaded).
VALIDATE_TIMESTEP = 0.002
VALIDATE_SQUEEZE_STEPS = 100
VALIDATE_DISTURB_STEPS = 150
# The squeeze's set-points move linearly from the start (fingertips touching,
# planned joints) to their targets over this many steps, then hold: a
# quasi-static close.  Set-points jumping at step 0 made the stiff fingers
# hit the object one after the other and knock it (CPU MuJoCo, 32 planned
# box grasps, contacts 0.3 mm off the surface: 18 held against 22 with the
# ramp from touching).
VALIDATE_SQUEEZE_RAMP_STEPS = 50
# Success thresholds: centre-of-mass displacement as a fraction of the hull's
# largest extent (10 mm for a 10 cm object) and rotation (10 degrees, in
# radians), both for the squeeze (from the initial pose) and for each
# disturbance (from the squeezed pose).
VALIDATE_MAX_DISPLACEMENT_REL = 0.1
VALIDATE_MAX_ROTATION = 0.17453292519943295
# Fingertip spheres: radius as a fraction of the hull's largest extent;
# set-point depth (the squeeze's spring travel) as a fraction of the radius,
# which sets kp = squeeze force / depth; initial clearance from the surface
# as a fraction of the radius (0: touching); mass as a fraction of the
# object's.
VALIDATE_FINGERTIP_RADIUS_REL = 0.06
VALIDATE_SQUEEZE_DEPTH_REL = 0.5
VALIDATE_START_GAP_REL = 0.0
VALIDATE_FINGER_MASS_REL = 0.2
# Hand mode: how far past its planned contact each fingertip is driven, as a
# fraction of the hull's largest extent (sets the joint gains).
VALIDATE_HAND_SQUEEZE_DEPTH_REL = 0.05
# Hand mode: each planned joint's inertia is raised (MuJoCo armature, a
# motor's reflected inertia) to at least this fraction of the object's mass
# at the joint's lever, m L^2, the fingertip mode's finger mass
# (VALIDATE_FINGER_MASS_REL).  The built-in three-finger hand's distal links
# weigh a few grams (joint inertia 8e-6 kg m^2): at the 2 ms step their
# position servos and stiff contacts chattered, so the step did not resolve
# the hand.  CPU MuJoCo, same model at 2 ms and 0.5 ms: on the 39 planned
# three-finger box grasps of bench_validate (--hand-seeds 64 --hand-steps
# 50) no squeeze held at 2 ms against 26 at 0.5 ms (squeeze displacements
# 15 mm apart, median); a symmetric three-finger grasp of a 4 cm sphere was
# thrown 35 mm by its squeeze (0.1 m in MJX), and pressed against a fixed
# sphere the joints still moved at 13 rad/s after 0.4 s, tips up to 2 mm
# deep.  With the added inertia 2 ms and 0.5 ms agree on all 39 grasps
# (squeeze displacements 0.06 mm apart, median; 30 squeezes held, 6 grasps
# held), and so they do for ratios 0.5 and 1.
VALIDATE_HAND_JOINT_MASS_REL = 0.2
# MuJoCo contact model: solref time constant in time steps (2 is MuJoCo's
# stiffest stable choice; damping ratio 1) and solimp; margins and gaps are 0.
# MuJoCo's default softness (0.02 s, 0.9-0.95) lets a loaded frictional
# contact creep ~5 cm/s; these cut the creep ~15x (CPU MuJoCo check, 10 cm
# box held antipodally under 1 g).  Torsional and rolling friction
# coefficients only act with condim 4 / 6.
VALIDATE_SOLREF_TIMESTEPS = 2.0
VALIDATE_SOLIMP = (0.99, 0.999, 0.0005, 0.5, 2.0)
VALIDATE_TORSIONAL_FRICTION = 0.005
VALIDATE_ROLLING_FRICTION = 0.0001
# MJX constraint-solver iterations (Newton; it stops earlier once converged)
# and line-search iterations.  8 Newton iterations left the parallel jaw's
# pad-on-box contacts (8 contact points) unconverged in MJX: a -y load slid
# the box 26 mm and turned it 10 degrees under one XLA CPU codegen and held
# it under another; with 20 it holds under both (1-2 mm, < 1 degree), as
# CPU MuJoCo does.
VALIDATE_SOLVER_ITERATIONS = 20
VALIDATE_LS_ITERATIONS = 8
# MuJoCo friction cone of the simulation (option/cone): "elliptic" is
# Coulomb's cone |f_t| <= mu f_n, what friction mu means here and in the
# exact-cone metric.  MuJoCo's "pyramidal" cone is |f_t1| + |f_t2| <= mu f_n
# in its contact frame: only mu / sqrt(2) along the frame's diagonals.  On the
# 96 random 4-contact box grasps of bench_validate --quick (mu 0.5) the
# pyramid let fingers slide where the fingers' compliant response asked for
# friction inside Coulomb's cone (3 of the 10 top-decile force-closure grasps
# held, against 6 with elliptic cones, same squeeze; 4 -> 11 of 96 in all),
# and its soft edges crept and chattered: in the 0.2 s squeeze the object
# crept 0.48 mm/s (median; 0.31 elliptic) and fingertips lost and re-hit
# the object 115 times over the 23 balanced grasps (39 elliptic), re-hitting
# 0.5 mm deep (CPU MuJoCo, which gave MJX's outcomes bit for bit in float64).
# The earlier note that elliptic cones "diverged under tangential loads" was
# not reproduced: in MJX (float32) no state went non-finite on those 128
# random and planned grasps; CPU MuJoCo's Newton stopped short on 3 of 64792
# steps with 8 line-search iterations (none with 20; same outcomes in MJX).
VALIDATE_CONE = "elliptic"
# Object density (kg/m^3) when no mass is given; masked fingertips are parked
# this many hull extents away.
VALIDATE_DENSITY = 1000.0
VALIDATE_PARK_DISTANCE_REL = 10.0
# The simulated hull's vertices closer than this fraction of its extent are
# welded before MuJoCo sees it: a scanned can's hull had 17 slivers (edges
# ~1e-7 of the extent) whose zero-length face normals made every MJX run on
# it non-finite.  Far above float rounding, far below any contact feature.
VALIDATE_HULL_WELD_REL = 1e-5
# A grasp is simulated as given only where its contacts lie on the simulated
# hull: each contact within this fraction of the hull's extent of the hull's
# boundary (0.5 mm on a 10 cm object, a twelfth of the fingertip radius and
# far above float32 rounding of mesh coordinates), and its normal within
# VALIDATE_ON_HULL_ANGLE (rad) of the hull's normal cone there (a face's
# normal, or between the normals of the faces meeting at an edge or a
# vertex, where a fingertip sphere's contact normal can be any of them).
# Elsewhere (a concavity, the inside of an open can) the fingertip touches
# another surface than the grasp's, so the outcome says nothing about the
# grasp: on the box and the shared meshes (160 random 4-contact grasps
# each, benchmarks/results/validate_cpu_meshes.json) all 6 of the 596
# non-force-closure grasps that "held" had such a contact.
VALIDATE_ON_HULL_DIST_REL = 0.005
VALIDATE_ON_HULL_ANGLE = 0.17453292519943295   # 10 degrees
# Balanced squeeze (gqjax.sim.validate.balanced_squeeze): contact forces are
# non-negative combinations of cone edges inside the simulated cone.  With
# the Coulomb (elliptic) cone of VALIDATE_CONE: k = 8 edges inscribed in the
# circular cone of VALIDATE_LP_CONE_FRACTION * mu = mu (92 % of mu in the
# worst direction, the pyramid of the Q1 metric).  MJX's 4-edge pyramid
# (cone="mujoco": n +- mu t1, n +- mu t2 in the contact frame MJX builds from
# the normal, mujoco.mjx math.make_frame: t1 = the unit projection of y, or
# of z when |n_y| >= 0.5; t2 = n x t1) is exactly the simulated cone when the
# simulation runs pyramidal cones, and is used then; inside the Coulomb cone
# it reaches only 71 %: on the 96 random box grasps of bench_validate --quick
# (mu 0.5) it left 4 of the 27 force-closure grasps with no balanced squeeze
# (they were squeezed by the least net wrench instead), 8 edges none, and it
# loaded the weakest finger less (median 0.13 F against 0.19 F).
VALIDATE_LP_CONE = 8
VALIDATE_LP_CONE_FRACTION = 1.0
# The LP maximises the least edge weight t (every edge carries at least
# t / (active edges) of the unit total) and pays VALIDATE_LP_PENALTY per unit
# of L1 net wrench (torque scaled by 1 / the hull's radius): a grasp with a
# balanced squeeze gets a zero net wrench (exact penalty, dual multipliers
# below it), one without gets the least net wrench within 1 / PENALTY.
VALIDATE_LP_PENALTY = 1e3
# Objective of the balanced squeeze LP.  "finger": every finger's normal
# force is at most the strongest finger's (the force limit, 1), and the LP
# maximises t with every edge weight >= t / k, i.e. each finger presses with
# t n_i plus a force inside its cone: the weakest finger's normal force and
# friction margin (mu t cos(pi/k) in any tangential direction) per unit of
# the finger force limit, the max-min margin of grasp force optimisation
# (Kerr & Roth 1986, Buss et al. 1996) under per-finger force limits.  That
# is the normalisation the squeeze is then applied in: a hand's fingers each
# have a force (torque) limit, and the squeeze scales the strongest finger
# to it (VALIDATE_SQUEEZE_RATIO), so the objective should be the weakest
# finger's margin relative to the strongest, not to the total.  "edge" (the
# objective before): the least edge weight per unit total normal force; at
# its optimum the weakest finger of the top-decile random box grasps of
# bench_validate pressed with 0.09-0.4 of the strongest.  Measured (CPU,
# bench_validate --quick --compare-objective; box seeds 0 and 1, bottle): the
# two optima differ by more than 0.02 in the weakest finger's normal force
# (per unit of the strongest) on 21 of 117 balanced grasps, and no grasp's
# outcome differs (320 grasps, and the 39 hand grasps); on the ten
# top-decile box grasps (seed 0) the old optimum already has the new
# optimal share t (to 0.001, HiGHS), so the objective was not what failed
# them (README, "Physics validation").
VALIDATE_SQUEEZE_OBJECTIVE = "finger"
# Interior-point iterations (Mehrotra predictor-corrector, float64): the
# problems (7 rows, 4m + 13 columns) converge to 1e-9 in 10-15 iterations;
# the iterate with the smallest residual-plus-gap is kept, so extra
# iterations cannot spoil a converged one.  Stop test: gap and residuals
# below VALIDATE_LP_STOP.
VALIDATE_LP_ITERATIONS = 25
VALIDATE_LP_STOP = 1e-9
# A squeeze counts as balanced when its net wrench (L1, per unit total normal
# force) is below this; the LP reaches ~1e-9 when a balanced one exists.
VALIDATE_LP_BALANCE_TOL = 1e-6
# Grasps per device batch when simulate() is given no batch_size: the batch
# is chunked and padded so every chunk reuses one compiled program.  On CPU
# the chunk stays at 32 grasps (192 runs): on the 2-core dev box (JAX
# 0.10.2, MuJoCo 4.1.0) one chunk of 64 (or 48) random box grasps deadlocked
# inside XLA's CPU runtime (every thread in a futex wait, no CPU use, three
# times out of three, with or without XNNPACK, Eigen threads or the
# concurrency scheduler), while the same 64 grasps ran in two chunks of 32,
# or in one chunk pinned to one core (taskset).  Throughput on CPU is the
# same either way (~3 validations/s on that box).
VALIDATE_BATCH_ACCELERATOR = 4096
VALIDATE_BATCH_CPU = 32
# CPU chunks of at most this many grasps compile with XLA's backend
# optimisation off (xla_backend_optimization_level 0): on the 2-core dev box
# that cut the compile of a 3-grasp box program from 11 s to 5 s while its
# run (18 runs x 250 steps) went from 0.2 s to 0.45 s; larger chunks run
# long enough for the optimised program to pay back.
VALIDATE_CPU_FAST_COMPILE_MAX = 16


# --- Contact planner: bundle trust-region ascent (gqjax.plan.ascent) ---------
# Lengths are fractions of the object size (the largest vertex distance from
# the centre), so a mesh in mm, cm or m plans the same grasps.
# Faces searched per contact per step (gqjax.plan.local_surface): the K
# allowed faces nearest the contact's current face.  64 keeps the local
# projection exact for steps up to r_64 / 2 - delta (0.044-0.13 of the
# size, median 0.078, on the 1280-face blob of bench_planner); a longer step
# is clipped to that reach.
PLAN_LOCAL_FACES = 64
# Floor of that per-contact reach: on very dense meshes the exact reach
# would stall the ascent, so steps up to this are allowed (the contact then
# lands on the closest listed face, still on the surface).
PLAN_LOCAL_REACH_FLOOR_REL = 0.01
# Offset of the contacts' anchor points outside the surface (the radius of
# the rounded edges they travel around; see gqjax.geometry.surface).  Smaller than
# the Adam planner's 0.05, which would eat most of the local reach.
PLAN_OFFSET_REL = 0.02
# Trust radius: the largest contact displacement of a step.  Starts at
# PLAN_STEP_REL, grows by PLAN_STEP_GROW after an accepted step (an
# increase of the objective), shrinks by PLAN_STEP_SHRINK after a rejected
# one, capped at PLAN_STEP_MAX_REL; a seed whose radius falls below
# PLAN_STEP_MIN_REL (11 rejections in a row from the start) is stalled.
PLAN_STEP_REL = 0.05
PLAN_STEP_MAX_REL = 0.2
PLAN_STEP_MIN_REL = 1e-3
PLAN_STEP_GROW = 1.5
PLAN_STEP_SHRINK = 0.7
# A run also ends (and its seed restarts) after this many steps: a seed that
# still creeps up by tiny accepted steps has found its basin.
PLAN_RUN_STEPS_MAX = 100
# Gradients kept per seed (the current point's and those of the rejected
# trial points since the last accepted step); the step direction is the
# minimum-norm point of their convex hull, computed with this many
# accelerated projected-gradient iterations on the simplex (median relative
# error 2e-4 against 2000 iterations on random 8 x 9 bundles).
PLAN_BUNDLE = 8
PLAN_MIN_NORM_ITERS = 16
# Fresh seeds are the best (by the ascent objective) of PLAN_SCREEN random
# area-weighted grasps each.
PLAN_SCREEN = 4
# Initial pool: 0 starts from screened seeds as above; N > 0 first screens
# N x seeds random grasps (batched, value only, charged to the time budget)
# and starts from the best distinct ones, later fresh restarts taking the
# pool's next best first (gqjax.plan.ascent.RestartSource.prefill).
# Measured at equal wall time (bench_planner, CPU, 64 seeds, 5 s, mu 0.5,
# k=8, 3 and 4 contacts; results/ab_pool0.json and ab_pool32.json, run back
# to back on five objects): pool 32 raised the best grasp on 5 of 10 rows and
# lowered it on 4, the median of the best 64 rose on 3 and fell on 7 -- no
# consistent gain, so it stays off.  (Against the earlier baseline run its
# medians looked 10% higher, but that run met about twice the load.)
PLAN_POOL = 0
# Restarts: this fraction starts from a perturbed elite (a grasp among the
# best PLAN_ELITE_TOP_FRACTION of the runs finished or under way), the rest
# from fresh screened seeds.  The perturbation is a tangent Gaussian of
# PLAN_ELITE_SIGMA_REL per contact (clipped to the local reach).  Measured
# with this code's prototype on the bench_planner blob (exact L1, mu 0.5, 3
# contacts, 64 seeds, one 20 s CPU run each, under varying load): fractions
# 0 / 0.5 / 0.8 gave a top-64 distinct median of 1.02 / 1.27 / 1.24 times
# the best random grasp of the same time, and 39 / 137 / 186 distinct grasps
# above it; sigma 0.05 / 0.1 / 0.2 at 0.5 gave 1.11 / 1.27 / 1.21.  Narrowing
# the parents and sigma over the budget, or moving one contact at a time,
# changed nothing beyond the run-to-run spread (3 seeds x 300 steps each).
PLAN_ELITE_FRACTION = 0.8
PLAN_ELITE_TOP_FRACTION = 0.125
PLAN_ELITE_SIGMA_REL = 0.1
# Exact (circular) L1 cones are ascended on their inscribed pyramid with this
# many edges (W_k is inside W, so its value is a lower bound), then the
# returned grasps are certified under the exact model: on force-closure
# grasps the exact solve costs about 9x the 8-edge one (64 top grasps of a
# random draw: 2845 us vs 321 us per grasp on the 2-core box), with a rank
# correlation of 0.967 between the two values.
PLAN_SURROGATE_EDGES = 8


# ---------------------------------------------------------------------------
# Driver (gqjax.engine.driver): how big batches are cut into chunks
# ---------------------------------------------------------------------------

# Working-set budget per chunk when the device does not report its memory
# (CPU): a few hundred MB keeps CI machines comfortable.
DRIVER_CPU_BUDGET_BYTES = 512 * 2**20
# Fraction of a GPU's memory limit one chunk may use: XLA keeps the while
# loop's carry twice (old/new) plus temporaries of the body.
DRIVER_DEVICE_FRACTION = 0.25
# Chunk bounds: below 64 rows per-call overhead dominates; above 2^18 rows a
# chunk's progress report comes too rarely to be useful.
DRIVER_MIN_CHUNK = 64
DRIVER_MAX_CHUNK = 1 << 18
# Small batches are padded up to a power of two (at least this) so that
# nearby batch sizes share one compiled program: compiling the solver costs
# seconds, padding at most doubles the work of a small batch.
DRIVER_MIN_BUCKET = 8
