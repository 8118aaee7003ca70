"""Contact wrench maps: from contact points and normals to 6-D wrench bases.

Every contact force is written in normalised coordinates
``c = (c0, c1, c2, c3)``:

    f   = c0 n + mu (c1 t1 + c2 t2)
    tau = gamma c3                      (soft fingers only)
    w   = [f, s ((p - c) x f + tau n)]

so ``c0`` is the normal force, ``(c1, c2)`` lies in the unit disk scaled by
``c0`` (``c0 = 1`` on the rim of D_i), and ``c3`` is the torsion fraction.  The
wrench is linear in ``c``: ``w = sum_r c_r * basis[r]`` with the per-contact
basis built here.  The hull-growth engine labels every support point with its
``c`` per contact; gradients re-evaluate the wrench from those labels
(envelope theorem), so the basis is where points, normals, friction, centre
and torque scale enter the metric differentiably.

All functions are written for one grasp; the drivers vmap them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from gqjax.linalg_small import dot, vecmat

from gqjax.wrench.model import GraspModel, tangent_frame


def contact_basis(points: jax.Array, normals: jax.Array, model: GraspModel) -> jax.Array:
    """Per-contact wrench basis, friction and torsion scales folded in.

    Args:
      points: (m, 3) contact points.
      normals: (m, 3) inward normals (normalised here).
      model: the GraspModel (numeric torque scale).
    Returns:
      (m, 4, 6) array ``E`` with ``w_i(c) = c @ E[i]``:
      ``E[i,0] = [n, s r x n]``, ``E[i,1] = mu [t1, s r x t1]``,
      ``E[i,2] = mu [t2, s r x t2]``, ``E[i,3] = gamma [0, s n]`` (zero for hard
      fingers; ``pi r_f^2 mu [0, s n]`` with Dex-Net's soft finger of radius
      ``r_f = soft_finger``), with ``r = p_i - c`` and ``(t1, t2)`` from
      ``model.tangent_frame``.
    """
    dtype = points.dtype
    m = points.shape[0]
    center = jnp.zeros(3, dtype) if model.center is None else jnp.asarray(model.center, dtype)
    s = jnp.asarray(model.torque_scale, dtype)
    mu = jnp.broadcast_to(jnp.asarray(model.friction, dtype), (m,))
    n, t1, t2 = jax.vmap(lambda x: tangent_frame(x, model.tangent_frame))(normals)
    r = points - center

    def wrench(f):
        return jnp.concatenate([f, s * jnp.cross(r, f)], axis=-1)

    e0 = wrench(n)
    e1 = mu[:, None] * wrench(t1)
    e2 = mu[:, None] * wrench(t2)
    if model.soft_finger is None:
        e3 = jnp.zeros_like(e0)
    else:
        gamma = jnp.broadcast_to(jnp.asarray(model.soft_finger, dtype), (m,))
        if model.soft_model == "dexnet":
            # Dex-Net's torsion magnitude: pi r^2 mu for a finger of radius r.
            gamma = jnp.pi * gamma * gamma * mu
        e3 = jnp.concatenate([jnp.zeros_like(n), (gamma * s)[:, None] * n], axis=-1)
    return jnp.stack([e0, e1, e2, e3], axis=1)


def rim_coefficients(model: GraspModel, dtype=jnp.float32) -> jax.Array:
    """Normalised coefficients of a linearized cone's primitive forces.

    Returns:
      (k', 4) rows ``(1, cos a_j, sin a_j, 0)`` for ``a_j = 2 pi j / k``, plus
      ``(1, 0, 0, +-1)`` for the two torsion poles of a soft finger
      (``k' = k + 2``), or ``(0, 0, 0, +-1)`` for Dex-Net's pure-torque
      columns (``soft_model="dexnet"``).
    """
    k = int(model.cone)
    a = 2.0 * jnp.pi * jnp.arange(k, dtype=dtype) / k
    rows = jnp.stack([jnp.ones_like(a), jnp.cos(a), jnp.sin(a), jnp.zeros_like(a)], axis=-1)
    if model.soft_finger is not None:
        c0 = 0.0 if model.soft_model == "dexnet" else 1.0
        poles = jnp.array([[c0, 0.0, 0.0, 1.0], [c0, 0.0, 0.0, -1.0]], dtype)
        rows = jnp.concatenate([rows, poles], axis=0)
    return rows


def wrench_from_coefficients(coeffs: jax.Array, basis: jax.Array) -> jax.Array:
    """Total wrench of per-contact coefficients.

    Args:
      coeffs: (m, 4) normalised coefficients, one row per contact.
      basis: (m, 4, 6) from :func:`contact_basis`.
    Returns:
      (6,) wrench ``sum_i coeffs[i] @ basis[i]``.
    """
    return vecmat(coeffs.reshape(-1), basis.reshape(-1, basis.shape[-1]))


def contact_wrench_sets(points, normals, model: GraspModel) -> jax.Array:
    """Primitive wrenches of a linearized model.

    Args:
      points: (m, 3) contact points.
      normals: (m, 3) inward normals.
      model: a GraspModel with ``cone=k``.
    Returns:
      (m, k', 6) wrenches, ``k' = k`` (``k + 2`` with soft fingers): the
      columns of the grasp matrix, contact by contact, in the model's tangent
      frame and soft-finger model (this is where other tools' conventions
      enter; see :mod:`gqjax.metrics.peers`).
    Raises:
      ValueError: for an exact cone, bad shapes or non-finite input.
    """
    from gqjax.wrench import checks as validation

    model.require_numeric_scale(conventions=False)
    if not model.linearized:
        raise ValueError("contact_wrench_sets needs a linearized cone (cone=k); "
                         "an exact cone has infinitely many primitive wrenches")
    points, normals = validation.check_contacts(points, normals, batch=False)
    basis = contact_basis(points, normals, model)
    rim = rim_coefficients(model, basis.dtype)
    return vecmat(rim[None, :, :], basis[:, None, :, :])


def wrench_scale(basis: jax.Array, mask: jax.Array | None = None) -> jax.Array:
    """The grasp's wrench scale S: the largest contact axis-wrench norm (>= 1).

    Args:
      basis: (m, 4, 6) contact basis.
      mask: optional (m,) bool of contacts in use.
    Returns:
      scalar, ``max_i |basis[i, 0]|``; 1 if no contact is in use.
    """
    norms = jnp.sqrt(dot(basis[:, 0], basis[:, 0]))
    if mask is not None:
        norms = jnp.where(mask, norms, 0.0)
    return jnp.maximum(jnp.max(norms), 1.0)
