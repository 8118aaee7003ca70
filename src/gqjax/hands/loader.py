"""Load MuJoCo MJCF hands for the hand-level planner (host side).

A :class:`Hand` bundles what the planner needs from an MJCF model:

* an MJX model for forward kinematics (``mujoco.mjx.put_model``).  MJX refuses
  geoms with collision margins/gaps it does not implement (the Shadow Hand in
  ../shared is one such model), so the loader edits a copy of the model
  through ``mujoco.MjSpec``: margins and gaps are zeroed, and if MJX still
  refuses, every collision is switched off -- the planner only needs
  kinematics (site and body poses), never MuJoCo's contacts.  The user's
  files are never modified.
* the fingertip sites (and a contact radius per tip: 0 when the site is on the
  pad surface, the sphere radius when the site is a round fingertip's centre);
* the hand frame: the root body (a child of the world holding every
  fingertip), its approach axis and grasp centre, used to place the seeds;
* the joints the planner moves (hinges and slides of the hand's subtree) with
  their ranges, and the linear limits of fixed (joint-coupling) tendons;
* the hand's collision geometry as spheres in body frames, for the
  hand-object penetration penalty (see :func:`collision_spheres`).

Built-in hands (MJCF written for this project, shipped inside the package):
:func:`parallel_jaw` and :func:`three_finger`.  They declare their fingertips
in ``<custom>`` fields (``gqjax_fingertips``, ``gqjax_tip_radius``,
``gqjax_palm``), which :func:`load_hand` reads from any model.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from gqjax import defaults

# Sphere spacing along a capsule/box, as a fraction of the sphere radius: the
# union of spheres then dips at most 1 - sqrt(1 - 0.25 s^2) ~ 13 % of the
# radius between neighbours at s = 1.
SPHERE_SPACING_REL = 1.0
# At most this many spheres per geom; mesh geoms use this many of their
# vertices (farthest-point subsampling) as radius-0 spheres.
MAX_SPHERES_PER_GEOM = 48
# Joints without limits are scaled by this range (rad or m) in the planner's
# normalised joint coordinates.
UNLIMITED_JOINT_SCALE = 1.0

BUILTIN_HANDS = ("parallel_jaw", "three_finger")


@dataclass
class Hand:
    """An MJCF hand ready for MJX kinematics (host object).

    Attributes:
      name: model name.
      mj_model: the (edited) compiled ``mujoco.MjModel``.
      mjx_model: its ``mujoco.mjx.Model``.
      qpos0: (nq,) default configuration (the "open" keyframe when present).
      joint_ids, joint_names: the J planned joints (hinge/slide of the hand).
      joint_qposadr: (J,) their qpos addresses.
      joint_lower, joint_upper: (J,) ranges (``UNLIMITED_JOINT_SCALE``-wide
        around qpos0 when unlimited).
      joint_limited: (J,) bool.
      tip_names, tip_site_ids: the m fingertip sites.
      tip_radius: (m,) contact radius per fingertip (m).
      root_body: the hand's root body id; the hand frame is its frame.
      root_pos, root_mat: its pose in the MJCF world at qpos0 ((3,), (3, 3)).
      palm_point: (3,) grasp centre in the hand frame (mean fingertip at qpos0).
      approach: (3,) unit approach axis in the hand frame.
      sphere_body: (K,) body of each collision sphere.
      sphere_center: (K, 3) sphere centres in their body frames.
      sphere_radius: (K,) radii.
      sphere_is_tip: (K,) bool, sphere belongs to a fingertip body.
      tendon_matrix: (T, J) fixed-tendon lengths ``A q + b`` ...
      tendon_offset: (T,) ... their ``b`` (contribution of fixed joints) ...
      tendon_lower, tendon_upper: (T,) ... and their limits.
    """

    name: str
    mj_model: object
    mjx_model: object
    qpos0: np.ndarray
    joint_ids: np.ndarray
    joint_names: list
    joint_qposadr: np.ndarray
    joint_lower: np.ndarray
    joint_upper: np.ndarray
    joint_limited: np.ndarray
    tip_names: list
    tip_site_ids: np.ndarray
    tip_radius: np.ndarray
    root_body: int
    root_pos: np.ndarray
    root_mat: np.ndarray
    palm_point: np.ndarray
    approach: np.ndarray
    sphere_body: np.ndarray
    sphere_center: np.ndarray
    sphere_radius: np.ndarray
    sphere_is_tip: np.ndarray
    tendon_matrix: np.ndarray
    tendon_offset: np.ndarray
    tendon_lower: np.ndarray
    tendon_upper: np.ndarray
    source: str = ""
    notes: list = field(default_factory=list)

    @property
    def num_fingertips(self) -> int:
        return len(self.tip_site_ids)

    @property
    def num_joints(self) -> int:
        return len(self.joint_ids)

    def initial_joints(self) -> np.ndarray:
        """(J,) the planned joints' values at ``qpos0``."""
        return self.qpos0[self.joint_qposadr].copy()


# ---------------------------------------------------------------------------
# Built-in hands
# ---------------------------------------------------------------------------

def builtin_path(name: str) -> Path:
    """Path of a built-in hand's MJCF file (package data)."""
    if name not in BUILTIN_HANDS:
        raise ValueError(f"unknown built-in hand {name!r}; choose one of {BUILTIN_HANDS}")
    ref = resources.files("gqjax.hands").joinpath(f"{name}.xml")
    return Path(str(ref))


def builtin_xml(name: str) -> str:
    """The MJCF text of a built-in hand."""
    if name not in BUILTIN_HANDS:
        raise ValueError(f"unknown built-in hand {name!r}; choose one of {BUILTIN_HANDS}")
    return resources.files("gqjax.hands").joinpath(f"{name}.xml").read_text()


def parallel_jaw() -> Hand:
    """The built-in parallel-jaw gripper (2 pad contacts; use soft fingers)."""
    return load_hand(builtin_xml("parallel_jaw"), name="parallel_jaw")


def three_finger() -> Hand:
    """The built-in three-finger gripper (3 round fingertips, 6 joints)."""
    return load_hand(builtin_xml("three_finger"), name="three_finger")


SHADOW_FINGERTIPS = ("robot0:S_fftip", "robot0:S_mftip", "robot0:S_rftip", "robot0:S_lftip",
                     "robot0:S_thtip")
# The Shadow Hand's tip sites sit 2 mm beyond the centre of the distal
# capsule's end cap (radius 7.05 mm, 8 mm for the thumb): model each tip as a
# sphere of about that radius around the site.
SHADOW_TIP_RADIUS = 0.007
# Fraction of each flexion range used for the Shadow Hand's initial pose.
SHADOW_PRESHAPE = 0.3


def shadow_hand(path: Union[str, os.PathLike], fingertips: Sequence[str] = SHADOW_FINGERTIPS,
                tip_radius: float = SHADOW_TIP_RADIUS) -> Hand:
    """The Shadow Dexterous Hand from gymnasium-robotics' MJCF (e.g. ../shared).

    Args:
      path: ``reach.xml`` (the scene) or ``robot.xml``'s including scene.
      fingertips: tip sites to use (default: all five).
      tip_radius: contact radius around each tip site.
    """
    import mujoco

    m = mujoco.MjModel.from_xml_path(os.fspath(path))
    q = np.asarray(m.qpos0, np.float64).copy()
    # A mild pre-shape (30 % flexion) so that the grasp centre lies in front
    # of the palm; abduction joints (ranges around 0) stay centred.
    for j in range(m.njnt):
        lo, hi = m.jnt_range[j]
        if m.jnt_limited[j] and lo >= 0:
            q[m.jnt_qposadr[j]] = lo + SHADOW_PRESHAPE * (hi - lo)
        elif m.jnt_limited[j] and hi <= 0:
            q[m.jnt_qposadr[j]] = hi - SHADOW_PRESHAPE * (hi - lo)
    return load_hand(path, fingertips=fingertips, tip_radius=tip_radius, qpos0=q,
                     palm_body="robot0:palm", name="shadow_hand")


# ---------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------

def _spec_from(source):
    import mujoco

    if isinstance(source, (str, os.PathLike)) and not str(source).lstrip().startswith("<"):
        path = os.fspath(source)
        if not os.path.exists(path):
            raise FileNotFoundError(f"MJCF file not found: {path}")
        return mujoco.MjSpec.from_file(path), path
    if isinstance(source, str):
        return mujoco.MjSpec.from_string(source), "<string>"
    raise ValueError(f"expected an MJCF path or XML string, got {type(source).__name__}")


def _custom_text(model, name):
    import mujoco

    tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, name)
    if tid < 0:
        return None
    adr, size = model.text_adr[tid], model.text_size[tid]
    return bytes(model.text_data[adr:adr + size]).split(b"\0")[0].decode()


def _custom_numeric(model, name):
    import mujoco

    nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if nid < 0:
        return None
    adr, size = model.numeric_adr[nid], model.numeric_size[nid]
    return np.asarray(model.numeric_data[adr:adr + size], np.float64)


def _zero_margins(spec):
    for g in spec.geoms:
        g.margin = 0.0
        g.gap = 0.0
    for p in spec.pairs:
        p.margin = 0.0
        p.gap = 0.0


def _disable_collisions(spec):
    for g in spec.geoms:
        g.contype = 0
        g.conaffinity = 0
    for p in list(spec.pairs):
        spec.delete(p)


def _put_mjx(spec, notes):
    """Compile the spec and place it in MJX, editing collisions if refused."""
    from mujoco import mjx

    _zero_margins(spec)
    model = spec.compile()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            return model, mjx.put_model(model)
    except NotImplementedError as exc:
        notes.append(f"mjx.put_model refused the collision setup ({exc}); collisions disabled")
    _disable_collisions(spec)
    model = spec.compile()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return model, mjx.put_model(model)


def _quat_mat(q):
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _farthest_points(pts, k):
    pts = np.asarray(pts, np.float64)
    if len(pts) <= k:
        return pts
    chosen = [int(np.argmax(np.linalg.norm(pts - pts.mean(0), axis=1)))]
    d = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(pts - pts[i], axis=1))
    return pts[chosen]


def _line_spheres(half_len, r, max_n):
    """Centres along local z covering a segment of half-length ``half_len``."""
    if half_len <= 0 or r <= 0:
        return np.zeros((1, 3))
    n = int(min(max(2, math.ceil(2 * half_len / (SPHERE_SPACING_REL * r)) + 1), max_n))
    z = np.linspace(-half_len, half_len, n)
    return np.stack([np.zeros(n), np.zeros(n), z], 1)


def geom_spheres(model, g, max_n=MAX_SPHERES_PER_GEOM):
    """Spheres (centres in the geom frame, radii) approximating geom ``g``.

    sphere: itself; capsule: spheres along its axis; cylinder: like a capsule
    whose caps stay inside the cylinder's length; box/ellipsoid: spheres of
    the smallest half-size packed over the mid-plane normal to that axis
    (touching the faces); mesh: up to ``max_n`` vertices with radius 0.
    """
    import mujoco

    t = int(model.geom_type[g])
    size = np.asarray(model.geom_size[g], np.float64)
    G = mujoco.mjtGeom
    if t == G.mjGEOM_SPHERE:
        return np.zeros((1, 3)), np.array([size[0]])
    if t == G.mjGEOM_CAPSULE:
        c = _line_spheres(size[1], size[0], max_n)
        return c, np.full(len(c), size[0])
    if t == G.mjGEOM_CYLINDER:
        r, h = size[0], size[1]
        if h <= r:
            # A flat disc: spheres of radius h over the disc.
            ring = max(1, int(math.ceil((r - h) / (SPHERE_SPACING_REL * h))))
            pts = [np.zeros(3)]
            for k in range(1, ring + 1):
                rad = (r - h) * k / ring
                n = max(6, int(math.ceil(2 * math.pi * rad / (SPHERE_SPACING_REL * h))))
                a = 2 * math.pi * np.arange(n) / n
                pts += list(np.stack([rad * np.cos(a), rad * np.sin(a), np.zeros(n)], 1))
            c = np.asarray(pts)
            if len(c) > max_n:
                c = _farthest_points(c, max_n)
            return c, np.full(len(c), h)
        c = _line_spheres(h - r, r, max_n)
        return c, np.full(len(c), r)
    if t in (G.mjGEOM_BOX, G.mjGEOM_ELLIPSOID):
        half = size[:3]
        k = int(np.argmin(half))
        r = half[k]
        axes = [i for i in range(3) if i != k]
        grids = []
        for i in axes:
            span = max(half[i] - r, 0.0)
            n = max(1, int(math.ceil(2 * span / (SPHERE_SPACING_REL * r))) + 1) if span > 0 else 1
            grids.append(np.linspace(-span, span, n))
        u, v = np.meshgrid(*grids, indexing="ij")
        c = np.zeros((u.size, 3))
        c[:, axes[0]] = u.ravel()
        c[:, axes[1]] = v.ravel()
        if t == G.mjGEOM_ELLIPSOID:
            # Keep centres inside the ellipse of the mid-plane.
            q = (c[:, axes[0]] / half[axes[0]]) ** 2 + (c[:, axes[1]] / half[axes[1]]) ** 2
            c = c[q <= 1.0]
        if len(c) > max_n:
            c = _farthest_points(c, max_n)
        return c, np.full(len(c), r)
    if t == G.mjGEOM_MESH:
        mid = int(model.geom_dataid[g])
        adr, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        v = np.asarray(model.mesh_vert[adr:adr + n], np.float64)
        v = _farthest_points(v, max_n)
        return v, np.zeros(len(v))
    return np.zeros((0, 3)), np.zeros(0)


def collision_spheres(model, root_body, max_n=MAX_SPHERES_PER_GEOM):
    """Collision spheres of the hand's subtree in body frames.

    A geom counts as the hand's collision geometry when it belongs to a body
    under ``root_body`` and has ``contype`` or ``conaffinity`` set (visual-only
    geoms have both 0); planes and height fields are skipped.

    Returns:
      ``(body (K,), center (K, 3), radius (K,))``.
    """
    import mujoco

    G = mujoco.mjtGeom
    bodies, centers, radii = [], [], []
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        if b == 0 or int(model.body_rootid[b]) != root_body:
            continue
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue
        if int(model.geom_type[g]) in (G.mjGEOM_PLANE, G.mjGEOM_HFIELD):
            continue
        c, r = geom_spheres(model, g, max_n)
        if len(c) == 0:
            continue
        R = _quat_mat(model.geom_quat[g])
        cb = np.asarray(model.geom_pos[g], np.float64) + c @ R.T
        bodies.append(np.full(len(c), b))
        centers.append(cb)
        radii.append(r)
    if not bodies:
        return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0)
    return (np.concatenate(bodies).astype(np.int64), np.concatenate(centers),
            np.concatenate(radii))


def _subtree(model, root):
    return [b for b in range(model.nbody) if int(model.body_rootid[b]) == root and b != 0]


def load_hand(source, fingertips: Optional[Sequence[str]] = None,
              tip_radius: Union[None, float, Sequence[float]] = None,
              palm_site: Optional[str] = None, approach=None, keyframe: Optional[str] = "open",
              qpos0=None, palm_body: Optional[str] = None, name: Optional[str] = None, max_spheres_per_geom: int = MAX_SPHERES_PER_GEOM) -> Hand:
    """Load an MJCF hand (a file path, e.g. a MuJoCo Menagerie model, or XML text).

    Args:
      source: MJCF path or XML string.
      fingertips: names of the fingertip sites; default the model's
        ``gqjax_fingertips`` custom text.
      tip_radius: contact radius per tip (scalar or per tip); default the
        model's ``gqjax_tip_radius`` numeric, else 0 (sites on the pads).
      palm_site: a site whose z axis is the approach direction; default the
        model's ``gqjax_palm`` text, else the approach is the direction from
        the root body's origin to the mean fingertip at the mid-range pose.
      approach: explicit (3,) approach axis in the hand frame (overrides).
      keyframe: name of the keyframe giving ``qpos0`` when it exists.
      qpos0: explicit (nq,) initial configuration (overrides ``keyframe``).
      palm_body: a body; the approach axis is then the direction from its
        origin to the mean fingertip at ``qpos0`` (for hands without a palm
        site, e.g. the Shadow Hand's ``robot0:palm``).
      name: display name.
      max_spheres_per_geom: cap of the collision-sphere approximation.
    Returns:
      :class:`Hand`.
    Raises:
      ValueError: missing/unknown fingertip sites, tips on several root
        bodies, or a free/ball joint inside the hand.
    """
    import mujoco

    qpos0_override = qpos0
    spec, src = _spec_from(source)
    notes: list = []
    # Collision geometry is read before any MJX-driven edit turns it off.
    original = spec.compile()
    model, mx = _put_mjx(spec, notes)

    if fingertips is None:
        text = _custom_text(model, "gqjax_fingertips")
        if text is None:
            raise ValueError("name the fingertip sites (fingertips=[...]); the model declares "
                             "no 'gqjax_fingertips' custom text")
        fingertips = text.split()
    fingertips = list(fingertips)
    if not fingertips:
        raise ValueError("a hand needs at least one fingertip site")
    site_ids = []
    for s in fingertips:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s)
        if sid < 0:
            known = [model.site(i).name for i in range(model.nsite)]
            raise ValueError(f"site {s!r} not in the model; sites: {known}")
        site_ids.append(sid)
    site_ids = np.asarray(site_ids, np.int64)

    if tip_radius is None:
        tr = _custom_numeric(model, "gqjax_tip_radius")
        tip_radius = np.zeros(len(site_ids)) if tr is None else tr
    tip_radius = np.broadcast_to(np.asarray(tip_radius, np.float64), (len(site_ids),)).copy()
    if np.any(tip_radius < 0) or not np.all(np.isfinite(tip_radius)):
        raise ValueError("tip_radius must be finite and >= 0")

    roots = {int(model.body_rootid[model.site_bodyid[s]]) for s in site_ids}
    if len(roots) != 1 or 0 in roots:
        raise ValueError("the fingertip sites must all belong to one body tree under the world")
    root = roots.pop()
    bodies = set(_subtree(model, root))

    data = mujoco.MjData(model)
    qpos0 = np.asarray(model.qpos0, np.float64).copy()
    if keyframe is not None:
        kid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, keyframe)
        if kid >= 0:
            qpos0 = np.asarray(model.key_qpos[kid], np.float64).copy()
    if qpos0_override is not None:
        qpos0 = np.asarray(qpos0_override, np.float64).reshape(-1).copy()
        if qpos0.shape != (model.nq,):
            raise ValueError(f"qpos0 must have shape ({model.nq},), got {qpos0.shape}")

    J = mujoco.mjtJoint
    joint_ids = []
    for j in range(model.njnt):
        if int(model.jnt_bodyid[j]) not in bodies:
            continue
        t = int(model.jnt_type[j])
        if t in (J.mjJNT_FREE, J.mjJNT_BALL):
            raise ValueError(f"joint {model.joint(j).name!r} is a free/ball joint: the planner "
                             "moves the hand's root by its wrist pose and supports hinge and "
                             "slide joints only")
        joint_ids.append(j)
    joint_ids = np.asarray(joint_ids, np.int64)
    qadr = np.asarray(model.jnt_qposadr[joint_ids], np.int64)
    limited = np.asarray(model.jnt_limited[joint_ids], bool) if len(joint_ids) else np.zeros(0, bool)
    rng = np.asarray(model.jnt_range[joint_ids], np.float64).reshape(-1, 2)
    lo = np.where(limited, rng[:, 0], qpos0[qadr] - 0.5 * UNLIMITED_JOINT_SCALE)
    hi = np.where(limited, rng[:, 1], qpos0[qadr] + 0.5 * UNLIMITED_JOINT_SCALE)
    qpos0[qadr] = np.clip(qpos0[qadr], lo, hi)

    # Hand frame: the root body's pose at qpos0.
    data.qpos[:] = qpos0
    mujoco.mj_kinematics(model, data)
    root_pos = np.asarray(data.xpos[root], np.float64).copy()
    root_mat = np.asarray(data.xmat[root], np.float64).reshape(3, 3).copy()

    def to_hand(x):
        return (np.asarray(x, np.float64) - root_pos) @ root_mat

    palm_point = to_hand(data.site_xpos[site_ids]).mean(axis=0)
    if approach is None and palm_body is not None:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, palm_body)
        if bid < 0:
            raise ValueError(f"palm body {palm_body!r} not in the model")
        approach = palm_point - to_hand(data.xpos[bid])
    if approach is None:
        if palm_site is None:
            palm_site = _custom_text(model, "gqjax_palm")
        if palm_site is not None:
            pid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, palm_site)
            if pid < 0:
                raise ValueError(f"palm site {palm_site!r} not in the model")
            approach = np.asarray(data.site_xmat[pid], np.float64).reshape(3, 3)[:, 2] @ root_mat
        else:
            mid = qpos0.copy()
            mid[qadr] = 0.5 * (lo + hi)
            data.qpos[:] = mid
            mujoco.mj_kinematics(model, data)
            tips_mid = to_hand(data.site_xpos[site_ids]).mean(axis=0)
            approach = (tips_mid if np.linalg.norm(tips_mid) > defaults.APPROACH_GUESS_MIN
                        else np.array([0.0, 0.0, 1.0]))
            data.qpos[:] = qpos0
            mujoco.mj_kinematics(model, data)
            notes.append("approach axis guessed from the mid-range fingertips")
    approach = np.asarray(approach, np.float64)
    if approach.shape != (3,) or np.linalg.norm(approach) <= 0:
        raise ValueError("approach must be a non-zero (3,) vector")
    approach = approach / np.linalg.norm(approach)

    sb, sc, sr = collision_spheres(original, root, max_spheres_per_geom)
    tip_bodies = {int(model.site_bodyid[s]) for s in site_ids}
    is_tip = np.asarray([int(b) in tip_bodies for b in sb], bool)

    # Fixed tendons over the hand's joints: length = A q + b with limits.
    col = {int(j): k for k, j in enumerate(joint_ids)}
    rows, offs, tlo, thi = [], [], [], []
    for t in range(model.ntendon):
        if not model.tendon_limited[t]:
            continue
        adr, num = model.tendon_adr[t], model.tendon_num[t]
        types = model.wrap_type[adr:adr + num]
        if num == 0 or np.any(types != mujoco.mjtWrap.mjWRAP_JOINT):
            continue
        row = np.zeros(len(joint_ids))
        off = 0.0
        touches = False
        for w in range(adr, adr + num):
            j = int(model.wrap_objid[w])
            coef = float(model.wrap_prm[w])
            if j in col:
                row[col[j]] += coef
                touches = True
            else:
                off += coef * qpos0[model.jnt_qposadr[j]]
        if touches:
            rows.append(row)
            offs.append(off)
            tlo.append(model.tendon_range[t, 0])
            thi.append(model.tendon_range[t, 1])
    nJ = len(joint_ids)
    return Hand(
        name=name or spec.modelname or "hand",
        mj_model=model, mjx_model=mx, qpos0=qpos0, joint_ids=joint_ids,
        joint_names=[model.joint(int(j)).name for j in joint_ids], joint_qposadr=qadr,
        joint_lower=lo, joint_upper=hi, joint_limited=limited, tip_names=fingertips,
        tip_site_ids=site_ids, tip_radius=tip_radius, root_body=int(root), root_pos=root_pos,
        root_mat=root_mat, palm_point=palm_point, approach=approach, sphere_body=sb,
        sphere_center=sc, sphere_radius=sr, sphere_is_tip=is_tip,
        tendon_matrix=np.asarray(rows, np.float64).reshape(-1, nJ),
        tendon_offset=np.asarray(offs, np.float64), tendon_lower=np.asarray(tlo, np.float64),
        tendon_upper=np.asarray(thi, np.float64), source=src, notes=notes)
