# GraspIt!'s epsilon quality (Q1): L1 norm, 8 friction edges in GraspIt!'s
# contact frame, torques (p - c) x f / maxRadius about the centre of gravity.
# GraspIt! takes friction from its material table; 0.5 is a typical value.
# peer: graspit makes `gqjax score` write GraspIt!'s own number into each
# grasp's result.value (-1.0 when the origin is outside the wrench space);
# gqjax's certified signed value stays in result.lower and result.gqjax_value.
# Mirrors gqjax.peers.PRESETS["graspit"].
peer: graspit
model:
  friction: 0.5
  cone: 8
  norm: l1
  torque_scale: radius
  center: com
  soft_finger: null
  soft_model: elliptic
  tangent_frame: graspit
