"""Object geometry (pipeline stage 1): meshes and the surfaces contacts lie on.

* :mod:`gqjax.geometry.mesh` -- host-side mesh loading and checks (the one
  loader every command uses), units, centre of mass, torque scale, contact
  distance to the surface;
* :mod:`gqjax.geometry.surface` -- the planners' surface: host preparation
  and traceable single-point queries (closest point, winding number, SDF).
"""
