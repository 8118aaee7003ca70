# GraspIt!'s epsilon quality (Q1): L1 norm, linearized cones (8 edges), torques
# about the centre of mass scaled by 1 / (largest vertex distance) ("radius").
# GraspIt! takes friction from its material table; 0.5 is a typical value.
model:
  friction: 0.5
  cone: 8
  norm: l1
  torque_scale: radius
  center: com
