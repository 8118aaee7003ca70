# Dex-Net 2.0's quasi-static Ferrari-Canny L1 (dexnet grasping/quality config):
# quality_method ferrari_canny_L1, friction_coef 0.5, num_cone_faces 8,
# soft_fingers 1, torque_scaling 1000 (torques in N*mm for metre meshes).
# Dex-Net's soft finger adds a torsional wrench; gqjax's soft_finger is the
# elliptic torsional limit gamma, set here to a 1 cm finger radius times mu.
model:
  friction: 0.5
  cone: 8
  norm: l1
  torque_scale: 1000.0
  center: com
  soft_finger: 0.005
