"""Spreading a batch of grasps over all local devices (issue 9).

JAX's own distribution, no scheduler: a 1-D :class:`jax.sharding.Mesh` over
the devices with the batch axis ``"batch"``, and :func:`jax.shard_map` so
that each device solves its slice of the batch independently (hull growth's
lane queue then refills from the device's own rows; no cross-device traffic
inside the solve).  Rows are independent, so sharded results equal
single-device ones.  Several hosts: call :func:`jax.distributed.initialize`
before the first gqjax call; :func:`jax.devices` then spans every host.

Every solve (``ferrari_canny``, ``ows_quality``, the planners' seeds, the
common-grasp enumeration) goes through :func:`gqjax.engine.solve`,
which calls :func:`shard_batch`, so all of them spread without extra code.
A batch whose size is not a multiple of the device count runs on one device
(the driver pads its chunks to powers of two, which divide any power-of-two
device count).
"""

from __future__ import annotations

from typing import Callable, Optional, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, PartitionSpec

BATCH_AXIS = "batch"
_devices: Optional[tuple] = None   # None: all of jax.devices()


def set_devices(devices: Optional[Sequence] = None) -> None:
    """Devices to spread over (None: all; a one-element list turns sharding off)."""
    global _devices
    _devices = None if devices is None else tuple(devices)


def devices() -> tuple:
    """The devices batches are spread over."""
    return tuple(jax.devices()) if _devices is None else _devices


def batch_mesh(batch: int) -> Optional[Mesh]:
    """A 1-D mesh for a batch of ``batch`` rows, or None to stay on one device."""
    devs = devices()
    if len(devs) <= 1 or batch % len(devs) != 0:
        return None
    return Mesh(np.asarray(devs), (BATCH_AXIS,))


def shard_batch(fn: Callable, *args):
    """``fn(*args)`` with axis 0 of every leaf of ``args`` (and of the
    output) split over the devices; plain ``fn(*args)`` on one device.

    ``fn`` must treat rows independently (vmapped or row-wise code).  Values
    ``fn`` closes over are replicated.
    """
    leaves = jax.tree_util.tree_leaves(args)
    if not leaves:
        return fn(*args)
    mesh = batch_mesh(int(leaves[0].shape[0]))
    if mesh is None:
        return fn(*args)
    spec = PartitionSpec(BATCH_AXIS)
    in_specs = jax.tree_util.tree_map(lambda _: spec, args)
    # check_vma off: the solver's while loops carry per-row state whose
    # replication the checker cannot infer; every output is per-row.
    return jax.shard_map(fn, mesh=mesh, in_specs=in_specs, out_specs=spec,
                         check_vma=False)(*args)
