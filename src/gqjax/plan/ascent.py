"""Bundle trust-region ascent of the certified quality (the contact planner's default).

Why plain gradient ascent stalls.  The quality ``Q = min_u h_W(u)`` is a
minimum over the wrench space's facets; the engine's envelope-theorem
gradient is the gradient of the weakest facet only, so a step along it
raises that facet and lowers a neighbour, and the iterate zigzags across the
kink where the two are equal.  Measured on a deformed icosphere (exact L1,
mu 0.5, 3 contacts, 64 random seeds): a monotone trust-region ascent along
the gradient collapsed its step radius on 95% of the seeds within 40 steps
(median Q 0.022); along the bundle direction below, the median reached 0.045
in 40 steps and 0.060 in 80 (8-10 gradients kept), and of the seeds it then
stalls, 16 random perturbations per seed (radii 0.003-0.1 of the size)
improve only 20-25% by more than 0.1%: the rest are local maxima, far below
the best grasps (about 0.2), so restarts decide the rest.  Adam (the
previous planner) moves through the kinks on momentum but oscillates there
instead of converging.

What this module does, per seed, all seeds in one compiled step:

* **Bundle direction.**  The gradients at the current point and at the
  trial points rejected since the last accepted step (each of a different
  weakest facet) are kept; the step direction is the minimum-norm point of
  their convex hull (each projected onto the contacts' tangent planes), the
  direction that raises all of those facets at once (gradient sampling /
  bundle methods for max-min problems).  It costs no extra evaluation: the
  rejected trials' gradients were computed anyway.
* **Trust radius relative to the object.**  The largest contact
  displacement of a step starts at ``PLAN_STEP_REL`` of the size, grows
  after an accepted step and shrinks after a rejected one; a step is
  accepted only if the objective increases (a backtracking line search
  along the surface, one evaluation per step), so each seed's objective is
  monotone between restarts.
* **Local projection.**  Contacts are held as anchor points ``delta``
  outside the surface and read as their closest surface points on the faces
  near their current face (:mod:`gqjax.plan.local_surface`): exact for
  steps within the local reach, O(K) instead of O(F) per contact.
* **Restarts.**  A seed whose radius falls below ``PLAN_STEP_MIN_REL`` (a
  local maximum, to the radius) or that ran ``PLAN_RUN_STEPS_MAX`` steps is
  archived and restarted, from a perturbed elite (``PLAN_ELITE_FRACTION``)
  or from a fresh seed that is the best of ``PLAN_SCREEN`` random grasps.
  The restart's first evaluation is that step's trial evaluation (no extra
  cost).
* **Cheaper ascent model.**  Exact-cone L1 models ascend on the inscribed
  ``PLAN_SURROGATE_EDGES``-edge pyramid (a lower bound, about 9x cheaper on
  force-closure grasps); every returned grasp is then certified under the
  caller's model.

The result (:func:`gqjax.plan.plan_contacts`) is the best distinct grasps of
all runs, ranked by the ascent objective, de-duplicated (copies in the same
grid cells dropped first, :func:`collapse_copies`; then
:func:`gqjax.plan.distinct_grasps`, ``defaults.DISTINCT_TOL_REL`` of the
size), certified by the engine under the caller's model and config, and
sorted by that certified value (feasible first).
"""

from __future__ import annotations

import functools
import time
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults
from gqjax.geometry import surface as surface_lib
from gqjax.metrics.gws import ferrari_canny
from gqjax.plan import local_surface
from gqjax.plan.local_surface import LocalFaces

sg = jax.lax.stop_gradient


class BundleState(NamedTuple):
    """Per-seed state of the ascent (leading axis: seeds S)."""

    anchor: jax.Array      # (S, m, 3) points delta outside the surface
    face: jax.Array        # (S, m) int32 current faces
    point: jax.Array       # (S, m, 3) contacts (closest surface points)
    normal: jax.Array      # (S, m, 3) unit inward normals
    objective: jax.Array   # (S,) J = Q_ascent - penalties
    value: jax.Array       # (S,) ascent-model quality value
    feasible: jax.Array    # (S,) bool
    bundle: jax.Array      # (S, B, m, 3) gradients of J (slot 0: current point's)
    bmask: jax.Array       # (S, B) bool slots in use
    count: jax.Array       # (S,) int32 rejections since the last accepted step
    radius: jax.Array      # (S,) trust radius (absolute)
    run_steps: jax.Array   # (S,) int32 steps since the seed's (re)start
    start_point: jax.Array   # (S, m, 3) the run's first contacts
    start_normal: jax.Array  # (S, m, 3)
    start_value: jax.Array   # (S,) ascent value there


class Hyper(NamedTuple):
    """Traced step parameters (absolute lengths; changing them compiles nothing)."""

    radius0: jax.Array
    radius_max: jax.Array
    grow: jax.Array
    shrink: jax.Array


# ---------------------------------------------------------------------------
# Minimum-norm point of a convex hull of a few vectors
# ---------------------------------------------------------------------------

def _simplex_projection(v):
    """Euclidean projection of each row of ``v`` (..., B) onto the simplex."""
    B = v.shape[-1]
    u = -jnp.sort(-v, axis=-1)
    css = jnp.cumsum(u, axis=-1) - 1.0
    k = jnp.arange(1, B + 1, dtype=v.dtype)
    rho = jnp.sum(u - css / k > 0, axis=-1, keepdims=True)
    theta = jnp.take_along_axis(css, jnp.maximum(rho - 1, 0), axis=-1) / jnp.maximum(rho, 1)
    return jnp.maximum(v - theta, 0.0)


def min_norm_point(G, mask, iters: int = defaults.PLAN_MIN_NORM_ITERS):
    """Approximate minimum-norm point of ``conv{G_b : mask_b}`` per row.

    Accelerated projected gradient (FISTA) on the weights' simplex, masked
    slots held at weight 0.

    Args:
      G: (S, B, D) vectors.
      mask: (S, B) bool, at least one True per row.
      iters: iterations.
    Returns:
      ``(point (S, D), weights (S, B))``.
    """
    gram = jnp.einsum("sbd,scd->sbc", G, G)
    scale = jnp.max(jnp.abs(gram), axis=(1, 2), keepdims=True)
    gram = gram / jnp.where(scale > 0, scale, 1.0)
    lip = jnp.max(jnp.sum(jnp.abs(gram), axis=-1), axis=-1, keepdims=True)
    lip = jnp.where(lip > 0, lip, 1.0)
    w0 = jnp.where(mask, 1.0, 0.0).astype(G.dtype)
    w0 = w0 / jnp.maximum(jnp.sum(w0, axis=-1, keepdims=True), 1.0)
    off = jnp.asarray(-1e9, G.dtype)

    def body(_, carry):
        w, y, t = carry
        grad = jnp.einsum("sbc,sc->sb", gram, y)
        wn = _simplex_projection(jnp.where(mask, y - grad / lip, off))
        tn = 0.5 * (1.0 + jnp.sqrt(1.0 + 4.0 * t * t))
        return wn, wn + ((t - 1.0) / tn) * (wn - w), tn

    w, _, _ = jax.lax.fori_loop(0, int(iters), body, (w0, w0, jnp.ones((), G.dtype)))
    return jnp.einsum("sb,sbd->sd", w, G), w


# ---------------------------------------------------------------------------
# Objective and the compiled step
# ---------------------------------------------------------------------------

def _objective(x, face, surface, local, model, pen, config):
    """Sum of J over seeds, and per-seed auxiliaries (x: (S, m, 3) raw points)."""
    from gqjax.plan import contact_planner as CP

    pr, anchor = jax.vmap(jax.vmap(
        lambda f, y: local_surface.project_local(surface, local, f, y, pen.offset)))(face, x)
    q = ferrari_canny(pr.point, pr.normal, model, config=config)
    penalty, feasible = jax.vmap(lambda p: CP.contact_penalty(p, pen))(pr.point)
    value = CP.safe_quality(q.value)
    J = value - penalty
    return jnp.sum(J), (J, sg(value), pr.point, pr.normal, pr.face, feasible, anchor)


def _tangent(v, anchor, point):
    """Remove from ``v`` (..., m, 3) its component along the offset directions."""
    u = anchor - point
    n = jnp.sqrt(jnp.sum(u * u, axis=-1, keepdims=True))
    u = u / jnp.where(n > 0, n, 1.0)
    return v - jnp.sum(v * u, axis=-1, keepdims=True) * u


def _where(mask, a, b):
    return jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - mask.ndim)), a, b)


@functools.partial(jax.jit, static_argnames=("config",))
def bundle_step(state: BundleState, restart, restart_x, restart_face, surface, local: LocalFaces,
                model, pen, hyper: Hyper, *, config):
    """One trial evaluation (value and gradient) per seed, accepted if J rises.

    Rows with ``restart`` True take ``restart_x`` (raw points, projected from
    ``restart_face``) as an unconditionally accepted trial: their run starts
    there, with a fresh bundle and radius.

    Returns:
      ``(new_state, accepted (S,) bool)``.
    """
    S, B, m, _ = state.bundle.shape
    G = jax.vmap(lambda b: _tangent(b, state.anchor, state.point), 1, 1)(state.bundle)
    d, _ = min_norm_point(G.reshape(S, B, m * 3), state.bmask)
    d = d.reshape(S, m, 3)
    dn = jnp.max(jnp.sqrt(jnp.sum(d * d, axis=-1)), axis=-1)
    step = d * (state.radius / jnp.where(dn > 0, dn, 1.0))[:, None, None]
    # Per contact, at most its local reach (exact local projection).
    sl = jnp.sqrt(jnp.sum(step * step, axis=-1))
    reach = local.reach[state.face]
    step = step * jnp.minimum(1.0, reach / jnp.where(sl > 0, sl, 1.0))[..., None]
    x = _where(restart, restart_x, state.anchor + step)
    face = _where(restart, restart_face, state.face)
    (_, aux), g = jax.value_and_grad(_objective, has_aux=True)(x, face, surface, local, model,
                                                               pen, config)
    J, value, point, normal, fnew, feasible, anchor = aux
    g = jnp.where(jnp.isfinite(g), g, 0.0)
    improved = (J > state.objective) & (dn > 0) & jnp.isfinite(J)
    acc = restart | improved
    slot = 1 + state.count % (B - 1)
    onehot = jnp.arange(B)[None, :] == slot[:, None]                   # (S, B)
    first = jnp.arange(B)[None, :] == 0
    b_rej = jnp.where(onehot[..., None, None], g[:, None], state.bundle)
    b_acc = jnp.where(first[..., None, None], g[:, None], jnp.zeros_like(state.bundle))
    radius = jnp.where(restart, hyper.radius0,
                       jnp.where(improved, jnp.minimum(state.radius * hyper.grow, hyper.radius_max),
                                 state.radius * hyper.shrink))
    new = BundleState(
        anchor=_where(acc, anchor, state.anchor), face=_where(acc, fnew, state.face),
        point=_where(acc, point, state.point), normal=_where(acc, normal, state.normal),
        objective=_where(acc, J, state.objective), value=_where(acc, value, state.value),
        feasible=_where(acc, feasible, state.feasible),
        bundle=_where(acc, b_acc, b_rej),
        bmask=jnp.where(acc[:, None], first, state.bmask | onehot),
        count=jnp.where(acc, 0, state.count + 1),
        radius=radius,
        run_steps=jnp.where(restart, 0, state.run_steps + 1),
        start_point=_where(restart, point, state.start_point),
        start_normal=_where(restart, normal, state.start_normal),
        start_value=_where(restart, value, state.start_value))
    return new, acc


@functools.partial(jax.jit, static_argnames=("n", "m", "config"))
def screen(surface, model, pen, key, *, n, m, config):
    """``n`` random area-weighted grasps and their ascent objective (no gradient).

    Also the random-sampling baseline of ``benchmarks/bench_planner.py``.

    Returns:
      ``(J (n,), value (n,), feasible (n,), points (n, m, 3), normals
      (n, m, 3), faces (n, m))``: ``value`` is the engine's (certified)
      value of ``model`` at the sampled contacts.
    """
    from gqjax.plan import contact_planner as CP

    pts, nrm, faces = surface_lib.sample_surface(surface, key, n * m)
    pts, nrm, faces = pts.reshape(n, m, 3), nrm.reshape(n, m, 3), faces.reshape(n, m)
    q = ferrari_canny(pts, nrm, model, config=config)
    penalty, feasible = jax.vmap(lambda p: CP.contact_penalty(p, pen))(pts)
    value = CP.safe_quality(q.value)
    return value - penalty, q.value, feasible, pts, nrm, faces


def empty_state(S, m, dtype, bundle_size):
    z3 = jnp.zeros((S, m, 3), dtype)
    zs = jnp.zeros((S,), dtype)
    return BundleState(
        anchor=z3, face=jnp.zeros((S, m), jnp.int32), point=z3, normal=z3,
        objective=jnp.full((S,), -jnp.inf, dtype), value=zs, feasible=jnp.zeros((S,), bool),
        bundle=jnp.zeros((S, bundle_size, m, 3), dtype),
        bmask=jnp.zeros((S, bundle_size), bool).at[:, 0].set(True),
        count=jnp.zeros((S,), jnp.int32), radius=zs, run_steps=jnp.zeros((S,), jnp.int32),
        start_point=z3, start_normal=z3, start_value=zs)


# ---------------------------------------------------------------------------
# Host driver
# ---------------------------------------------------------------------------

class Archive:
    """Finished runs (host numpy), appended at every restart."""

    FIELDS = ("point", "normal", "anchor", "face", "objective", "value", "feasible",
              "start_point", "start_normal", "start_value")

    def __init__(self, top: int):
        self.parts = {k: [] for k in self.FIELDS}
        self.size = 0
        self.top_n = int(top)
        self.top = None

    def add(self, host_state: dict, rows):
        if len(rows) == 0:
            return
        new = {k: host_state[k][rows] for k in self.FIELDS}
        for k in self.FIELDS:
            self.parts[k].append(new[k])
        self.size += len(rows)
        # The best ``top`` finished runs, for elite restarts.
        both = new if self.top is None else {k: np.concatenate([self.top[k], new[k]])
                                              for k in self.FIELDS}
        J = np.where(both["feasible"] & np.isfinite(both["objective"]), both["objective"],
                     -np.inf)
        keep = np.argsort(-J, kind="stable")[:self.top_n]
        self.top = {k: v[keep] for k, v in both.items()}

    def elite_pool(self, host_state: dict) -> dict:
        """The best finished runs and every current seed."""
        if self.top is None:
            return {k: host_state[k] for k in self.FIELDS}
        return {k: np.concatenate([self.top[k], host_state[k]]) for k in self.FIELDS}

    def arrays(self, extra: Optional[dict] = None) -> dict:
        out = {}
        for k in self.FIELDS:
            parts = list(self.parts[k]) + ([extra[k]] if extra is not None else [])
            out[k] = np.concatenate(parts) if parts else None
        return out


def host_state(state: BundleState) -> dict:
    return {k: np.asarray(getattr(state, k)) for k in Archive.FIELDS + ("radius", "run_steps")}


class RestartSource:
    """Restart points: perturbed elites and fresh screened seeds (host side)."""

    def __init__(self, *, surface, model, pen, m, S, screen_factor, elite_fraction, sigma,
                 reach, key, config, size, rng):
        self.surface, self.model, self.pen, self.config = surface, model, pen, config
        self.m, self.S = m, S
        self.factor = max(int(screen_factor), 1)
        self.n_pool = self.factor * S
        self.keep = S
        self.elite_fraction = float(elite_fraction)
        self.sigma = float(sigma) * size
        # Infinite reach (every face listed) capped at the size: no step is longer.
        self.reach = np.minimum(np.asarray(reach, np.float64), float(size))
        self.key = key
        self.rng = rng
        self.queue_x = np.zeros((0, m, 3))
        self.queue_f = np.zeros((0, m), np.int64)
        self.evaluations = 0

    def _refill(self):
        self.key, sub = jax.random.split(self.key)
        J, _, _, pts, _, faces = screen(self.surface, self.model, self.pen, sub, n=self.n_pool,
                                        m=self.m, config=self.config)
        self.evaluations += self.n_pool
        J = np.asarray(J, np.float64)
        best = np.argsort(-np.where(np.isfinite(J), J, -np.inf), kind="stable")[:self.keep]
        self.queue_x = np.concatenate([self.queue_x, np.asarray(pts, np.float64)[best]])
        self.queue_f = np.concatenate([self.queue_f, np.asarray(faces)[best]])

    def prefill(self, n, first, tol):
        """Screen about ``n`` random grasps up front; return the best ``first``.

        The grasps are drawn in batches of the screening program (so nothing
        new compiles); the best distinct ones (``tol``, the distinct-grasp
        rule), at most ``n // screen_factor`` of them, best first, are
        queued ahead of later screened seeds, and the first ``first`` are
        returned (the initial seeds).  Fresh restarts then take the next
        best of the pool before newly screened seeds.
        """
        from gqjax.plan import contact_planner as CP

        Js, Xs, Fs = [], [], []
        done = 0
        while done < n:
            self.key, sub = jax.random.split(self.key)
            J, _, _, pts, _, faces = screen(self.surface, self.model, self.pen, sub,
                                            n=self.n_pool, m=self.m, config=self.config)
            self.evaluations += self.n_pool
            done += self.n_pool
            J = np.asarray(J, np.float64)
            Js.append(np.where(np.isfinite(J), J, -np.inf))
            Xs.append(np.asarray(pts, np.float64))
            Fs.append(np.asarray(faces))
        J, X, F = np.concatenate(Js), np.concatenate(Xs), np.concatenate(Fs)
        k = max(done // self.factor, int(first))
        top = np.argsort(-J, kind="stable")[:4 * k]
        keep = top[CP.distinct_grasps(X[top], tol)][:k]
        self.queue_x = np.concatenate([X[keep], self.queue_x])
        self.queue_f = np.concatenate([F[keep], self.queue_f])
        return self.fresh(int(first))

    def fresh(self, n):
        while len(self.queue_x) < n:
            self._refill()
        x, f = self.queue_x[:n], self.queue_f[:n]
        self.queue_x, self.queue_f = self.queue_x[n:], self.queue_f[n:]
        return x, f

    def elites(self, n, pool: dict):
        """``n`` perturbed copies of grasps among the best of ``pool``."""
        J = np.where(pool["feasible"], pool["objective"], -np.inf)
        J = np.where(np.isfinite(J), J, -np.inf)
        top = max(1, int(np.ceil(defaults.PLAN_ELITE_TOP_FRACTION * len(J))))
        best = np.argsort(-J, kind="stable")[:top]
        best = best[np.isfinite(J[best])]
        if len(best) == 0:
            return None
        par = self.rng.choice(best, n)
        anchor, point, face = pool["anchor"][par], pool["point"][par], pool["face"][par]
        u = anchor - point
        u /= np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), defaults.HOST_TINY)
        z = self.rng.normal(size=anchor.shape) * self.sigma
        z -= np.sum(z * u, axis=-1, keepdims=True) * u
        zl = np.linalg.norm(z, axis=-1, keepdims=True)
        lim = self.reach[face][..., None]
        z *= np.minimum(1.0, lim / np.maximum(zl, 1e-30 * lim))
        return anchor + z, face

    def draw(self, n, pool: Optional[dict]):
        """``n`` restart points (raw x, faces): elites first where available."""
        n_el = int(self.rng.binomial(n, self.elite_fraction)) if pool is not None else 0
        xs, fs = [], []
        if n_el:
            e = self.elites(n_el, pool)
            if e is None:
                n_el = 0
            else:
                xs.append(e[0])
                fs.append(e[1])
        if n - n_el:
            x, f = self.fresh(n - n_el)
            xs.append(x)
            fs.append(f)
        return np.concatenate(xs), np.concatenate(fs)


def run(prepared, m, model, pen, *, num_seeds, steps, key, config, time_budget, restarts,
        screen_factor, elite_fraction, elite_sigma, local, progress, init_points, t0, pool=0):
    """The ascent loop.  Returns ``(candidates dict, history dict, stats dict)``.

    ``pool`` > 0 (and no ``init_points``): the initial seeds are the best
    distinct of ``pool x num_seeds`` random grasps screened up front
    (:meth:`RestartSource.prefill`); that screening's wall time counts
    against ``time_budget``.
    """
    from gqjax.plan import contact_planner as CP

    surf = prepared.surface
    dt = prepared.dtype
    S, size = int(num_seeds), float(prepared.size)
    commit = CP.commit
    hyper = commit(Hyper(radius0=jnp.asarray(defaults.PLAN_STEP_REL * size, dt),
                         radius_max=jnp.asarray(defaults.PLAN_STEP_MAX_REL * size, dt),
                         grow=jnp.asarray(defaults.PLAN_STEP_GROW, dt),
                         shrink=jnp.asarray(defaults.PLAN_STEP_SHRINK, dt)))
    surf, local, model, pen = commit((surf, local, model, pen))
    seed = CP.seed_from_key(key)
    rng = np.random.default_rng(seed)
    src = RestartSource(surface=surf, model=model, pen=pen, m=m, S=S, screen_factor=screen_factor,
                        elite_fraction=elite_fraction, sigma=elite_sigma,
                        reach=np.asarray(local.reach, np.float64),
                        key=jax.random.PRNGKey(seed + 1), config=config, size=size, rng=rng)
    state = commit(empty_state(S, m, dt, defaults.PLAN_BUNDLE))
    t_pool = 0.0
    if init_points is None and pool and int(pool) > 0:
        tp = time.perf_counter()
        rx, rf = src.prefill(int(pool) * S, S, defaults.DISTINCT_TOL_REL * size)
        t_pool = time.perf_counter() - tp
    elif init_points is not None:
        x0 = np.asarray(init_points, np.float64)
        pr = surface_lib.project_points(surf, jnp.asarray(x0, dt))
        rx, rf = np.asarray(pr.point, np.float64), np.asarray(pr.face)
    elif screen_factor and screen_factor > 0:
        rx, rf = src.fresh(S)
    else:
        pts, faces = prepared.sample(S * m, seed=seed)
        rx, rf = pts.reshape(S, m, 3), faces.reshape(S, m)
    restart = np.ones(S, bool)
    archive = Archive(top=S)
    r_min = defaults.PLAN_STEP_MIN_REL * size
    hist = {k: [] for k in ("quality", "objective", "time", "step_size", "restarts")}
    evals = 0
    runs = 0
    n_eval = int(steps) + 1
    for t in range(n_eval):
        state, _ = bundle_step(state, *commit((jnp.asarray(restart), jnp.asarray(rx, dt),
                                               jnp.asarray(rf, jnp.int32))),
                               surf, local, model, pen, hyper, config=config)
        evals += S
        runs += int(restart.sum())
        hs = host_state(state)
        hist["quality"].append(hs["value"])
        hist["objective"].append(hs["objective"])
        hist["step_size"].append(float(np.median(hs["radius"])) / size)
        hist["restarts"].append(int(restart.sum()))
        hist["time"].append(time.perf_counter() - t0)
        if progress is not None:
            progress(t + 1, n_eval)
        out_of_time = (time_budget is not None
                       and hist["time"][-1] - hist["time"][0] + t_pool >= float(time_budget))
        if t + 1 == n_eval or out_of_time:
            break
        restart = np.zeros(S, bool)
        if restarts:
            restart = (hs["radius"] < r_min) | (hs["run_steps"] >= defaults.PLAN_RUN_STEPS_MAX)
        if restart.any():
            rows = np.nonzero(restart)[0]
            archive.add(hs, rows)
            pool = archive.elite_pool(hs)
            x, f = src.draw(len(rows), pool)
            rx = np.array(hs["anchor"])
            rf = np.array(hs["face"])
            rx[rows], rf[rows] = x, f
        else:
            rx, rf = hs["anchor"], hs["face"]
    cand = archive.arrays(extra=hs)
    history = {
        "quality": np.stack(hist["quality"]),
        "objective": np.stack(hist["objective"]),
        "time": np.asarray(hist["time"]),
        "step_size": np.asarray(hist["step_size"]),
        "learning_rate": np.asarray(hist["step_size"]),
        "restarts": np.asarray(hist["restarts"]),
    }
    hq = np.where(np.isfinite(history["quality"]), history["quality"], -np.inf)
    history["best_so_far"] = np.maximum.accumulate(hq.max(axis=1))
    stats = {"evaluations": evals + src.evaluations, "gradient_evaluations": evals,
             "screen_evaluations": src.evaluations, "runs": runs,
             "steps_run": len(history["time"]), "pool_s": t_pool}
    return cand, history, stats


def resolve_ascent_model(model, ascent_model):
    """The model the ascent climbs (see :func:`gqjax.plan.plan_contacts`)."""
    from gqjax.wrench.model import GraspModel

    if ascent_model is None:
        return model
    if isinstance(ascent_model, GraspModel):
        return ascent_model
    if ascent_model == "auto":
        if not model.linearized and model.norm == "l1":
            return model.replace(cone=defaults.PLAN_SURROGATE_EDGES)
        return model
    raise ValueError(f"ascent_model must be 'auto', None or a GraspModel, got {ascent_model!r}")


def collapse_copies(points, tol):
    """Indices of the grasps (in the given order) left after dropping copies.

    A grasp whose contacts, sorted, fall into the same cells of a grid of side
    ``tol / sqrt(3)`` as those of an earlier grasp is within ``tol`` of it in
    every contact (a copy under :func:`gqjax.plan.distinct_grasps`' rule), and
    is dropped.  Restarts from elites often climb back to the same maximum,
    and these clusters of copies would otherwise make the exact greedy rule
    quadratic; what is left then goes through that rule, so the final set is
    still pairwise more than ``tol`` apart.

    Args:
      points: (N, m, 3), best first.
      tol: the distinct-grasp tolerance (absolute).
    Returns:
      (K,) increasing indices of the first grasp of each cell key.
    """
    p = np.asarray(points, np.float64)
    N = len(p)
    if N == 0:
        return np.zeros(0, np.int64)
    side = float(tol) / np.sqrt(3.0) * (1.0 - 1e-9)
    q = np.floor(p / side).astype(np.int64)
    q -= q.reshape(-1, 3).min(axis=0)
    base = int(q.max()) + 1
    code = (q[..., 0] * base + q[..., 1]) * base + q[..., 2]        # (N, m), one per contact
    code = np.sort(code, axis=1)                                     # contact order irrelevant
    _, first = np.unique(code, axis=0, return_index=True)
    return np.sort(first).astype(np.int64)


def certify(points, normals, model, config, rows: int):
    """The engine's quality of ``points``/``normals`` (N <= rows), padded to ``rows``.

    Padding to a fixed row count lets calls with the same ``num_results``
    share one compiled engine program.
    """
    N = len(points)
    pad = rows - N
    if pad > 0:
        points = np.concatenate([points, np.repeat(points[:1], pad, 0)])
        normals = np.concatenate([normals, np.repeat(normals[:1], pad, 0)])
    q = ferrari_canny(jnp.asarray(points), jnp.asarray(normals), model, config=config)
    # Sliced on the host: an eager slice of a device array compiles a small
    # program for every new length.
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[:N], q)


def plan(prepared, m, model, pen, *, num_seeds, steps, key, config, time_budget, restarts,
         num_results, ascent_model, screen, elite_fraction, elite_sigma, local_faces, offset,
         progress, init_points, t0, pool=0):
    """:func:`gqjax.plan.plan_contacts` with ``method="bundle"`` (arguments checked there)."""
    from gqjax.plan import contact_planner as CP

    dt = prepared.dtype
    amodel = resolve_ascent_model(model, ascent_model)
    if amodel is not model:
        amodel = CP.resolve_model(amodel, prepared)
    if isinstance(local_faces, LocalFaces):
        local = local_faces
    else:
        local = local_surface.local_faces(prepared, int(local_faces), offset=offset)
    cand, history, stats = run(prepared, m, amodel, pen, num_seeds=num_seeds, steps=steps,
                               key=key, config=config, time_budget=time_budget,
                               restarts=restarts, screen_factor=screen,
                               elite_fraction=elite_fraction, elite_sigma=elite_sigma,
                               local=local, progress=progress, init_points=init_points, t0=t0,
                               pool=pool)
    # Rank every run's final grasp by the ascent objective (feasible first),
    # keep the best distinct ones, certify them under the caller's model.
    tol = CP.DISTINCT_TOL_REL * prepared.size
    order = CP.sort_order(cand["objective"], cand["feasible"])
    order = order[collapse_copies(cand["point"][order], tol)]
    keep = order[CP.distinct_grasps(cand["point"][order], tol)][:int(num_results)]
    n = len(keep)
    pts = np.concatenate([cand["point"][keep], cand["start_point"][keep]]).astype(dt)
    nrm = np.concatenate([cand["normal"][keep], cand["start_normal"][keep]]).astype(dt)
    q_all = certify(pts, nrm, model, config, 2 * int(num_results))          # numpy leaves
    q = jax.tree_util.tree_map(lambda a: a[:n], q_all)
    q0 = q_all.value[n:]
    final = CP.sort_order(q.value, cand["feasible"][keep])
    rows = keep[final]
    info = dict(stats, method="bundle", distinct_tol=tol, candidates=int(len(order)),
                ascent_model=amodel, local_faces=int(local.candidates.shape[1]))
    faces = np.asarray(prepared.face_index)[cand["face"][rows]]
    return CP.PlanResult(
        points=jnp.asarray(cand["point"][rows], dt), normals=jnp.asarray(cand["normal"][rows], dt),
        quality=jax.tree_util.tree_map(lambda a: jnp.asarray(a[final]), q),
        objective=jnp.asarray(cand["objective"][rows], dt),
        feasible=jnp.asarray(cand["feasible"][rows]), faces=jnp.asarray(faces),
        anchors=jnp.asarray(cand["anchor"][rows], dt),
        initial_points=jnp.asarray(cand["start_point"][rows], dt),
        initial_normals=jnp.asarray(cand["start_normal"][rows], dt),
        initial_quality=jnp.asarray(q0[final]), history=history, order=np.asarray(rows),
        wall_time=time.perf_counter() - t0, distinct=np.ones(n, bool), info=info)
