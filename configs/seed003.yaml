# Seed 003 (Sintov et al., 3D-OCOG common grasps): 5-edge pyramids, mu = 1.15,
# L1, torques in mm (torque_scale 1000 for metre meshes).
model:
  friction: 1.15
  cone: 5
  norm: l1
  torque_scale: 1000.0
  center: com
