# Seed 002 (Qiu & Kermani): the L-inf (Minkowski sum) metric with exact
# circular cones, mu = 0.3.  gqjax computes the correct set {(f, p x f)};
# the seed's own Cartesian-product boundary is gqjax.reference.continuous_boundary_q.
model:
  friction: 0.3
  cone: exact
  norm: linf
  torque_scale: 1.0
  center: com
