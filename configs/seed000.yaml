# Seed 000 (Liu & Carpin, partial quickhull): L1 GWS, k-edge pyramids (its
# workload uses k = 32), torque scale 1, torques about the given centre.
model:
  friction: 0.5
  cone: 32
  norm: l1
  torque_scale: 1.0
  center: com
