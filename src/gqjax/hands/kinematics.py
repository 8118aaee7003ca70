"""Device-side hand kinematics through MJX (jit/vmap/grad-able).

:func:`hand_forward` maps ONE hand configuration -- the wrist pose (pose of
the hand frame in the object frame) and the planned joint values -- to the
fingertip sites and the collision spheres in the object frame, with
``mujoco.mjx.kinematics`` doing the joint chain.  vmap it over seeds.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class HandArrays(NamedTuple):
    """The device arrays of a :class:`gqjax.hands.Hand` (a pytree)."""

    qpos0: jax.Array          # (nq,)
    qadr: jax.Array           # (J,) int32
    lower: jax.Array          # (J,)
    upper: jax.Array          # (J,)
    limited: jax.Array        # (J,) bool
    tip_ids: jax.Array        # (m,) int32
    tip_radius: jax.Array     # (m,)
    root_pos: jax.Array       # (3,)
    root_mat: jax.Array       # (3, 3)
    sphere_body: jax.Array    # (K,) int32
    sphere_center: jax.Array  # (K, 3)
    sphere_radius: jax.Array  # (K,)
    tendon_matrix: jax.Array  # (T, J)
    tendon_offset: jax.Array  # (T,)
    tendon_lower: jax.Array   # (T,)
    tendon_upper: jax.Array   # (T,)


def hand_arrays(hand, dtype) -> HandArrays:
    """Put a host :class:`gqjax.hands.Hand`'s arrays on the device."""
    f = lambda x: jnp.asarray(np.asarray(x, np.float64), dtype)  # noqa: E731
    i = lambda x: jnp.asarray(np.asarray(x), jnp.int32)  # noqa: E731
    return HandArrays(
        qpos0=f(hand.qpos0), qadr=i(hand.joint_qposadr), lower=f(hand.joint_lower),
        upper=f(hand.joint_upper), limited=jnp.asarray(hand.joint_limited, bool),
        tip_ids=i(hand.tip_site_ids), tip_radius=f(hand.tip_radius), root_pos=f(hand.root_pos),
        root_mat=f(hand.root_mat), sphere_body=i(hand.sphere_body),
        sphere_center=f(hand.sphere_center).reshape(-1, 3),
        sphere_radius=f(hand.sphere_radius), tendon_matrix=f(hand.tendon_matrix),
        tendon_offset=f(hand.tendon_offset), tendon_lower=f(hand.tendon_lower),
        tendon_upper=f(hand.tendon_upper))


def quat_to_mat(q):
    """Rotation matrix of a (not necessarily unit) quaternion ``[w, x, y, z]`` (4,)."""
    n2 = jnp.sum(q * q)
    q = q / jnp.sqrt(jnp.where(n2 > 0, n2, 1.0))
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
    ])


def mat_to_quat(R) -> np.ndarray:
    """Host helper: unit quaternion ``[w, x, y, z]`` of a rotation matrix (3, 3)."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, np.float64).reshape(9))
    return q


class HandPose(NamedTuple):
    """Hand geometry of one configuration, in the object frame."""

    tips: jax.Array       # (m, 3) fingertip sites
    spheres: jax.Array    # (K, 3) collision-sphere centres
    qpos: jax.Array       # (nq,) full MuJoCo configuration


def hand_forward(arrays: HandArrays, mjx_model, data0, wrist_pos, wrist_quat, joints) -> HandPose:
    """Fingertips and collision spheres of one configuration.

    Args:
      arrays: :class:`HandArrays`.
      mjx_model: the hand's ``mjx.Model``.
      data0: an ``mjx.Data`` of that model (``mjx.make_data``), any state.
      wrist_pos: (3,) position of the hand frame in the object frame.
      wrist_quat: (4,) its orientation ``[w, x, y, z]`` (normalised here).
      joints: (J,) planned joint values (qpos of the hand's hinges/slides).
    Returns:
      :class:`HandPose`.
    """
    from mujoco import mjx

    dtype = wrist_pos.dtype
    qpos = arrays.qpos0.astype(data0.qpos.dtype).at[arrays.qadr].set(
        joints.astype(data0.qpos.dtype))
    d = mjx.kinematics(mjx_model, data0.replace(qpos=qpos))
    Rw = quat_to_mat(wrist_quat)

    def to_object(xw):
        xh = (xw.astype(dtype) - arrays.root_pos) @ arrays.root_mat
        return xh @ Rw.T + wrist_pos

    tips = to_object(d.site_xpos[arrays.tip_ids])
    xpos = d.xpos[arrays.sphere_body].astype(dtype)
    xmat = d.xmat[arrays.sphere_body].astype(dtype)
    centers = xpos + jnp.einsum("kij,kj->ki", xmat, arrays.sphere_center)
    spheres = to_object(centers)
    return HandPose(tips=tips, spheres=spheres, qpos=qpos.astype(dtype))
