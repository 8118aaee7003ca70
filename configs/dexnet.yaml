# Dex-Net 2.0's quasi-static Ferrari-Canny L1 (its shipped quality config):
# ferrari_canny_L1, friction_coef 0.5, num_cone_faces 8, soft_fingers 1,
# finger_radius 0.005 m, torque_scaling 1000, moments about the centre of mass.
# peer: dexnet makes `gqjax score` write Dex-Net's own number into each
# grasp's result.value (0.0 when its force-closure test fails); gqjax's
# certified signed value stays in result.lower and result.gqjax_value.
# soft_finger is Dex-Net's finger radius: soft_model dexnet adds its two
# pure-torque columns +-pi r^2 mu s n per contact.  Mirrors
# gqjax.peers.PRESETS["dexnet"].
peer: dexnet
model:
  friction: 0.5
  cone: 8
  norm: l1
  torque_scale: 1000.0
  center: com
  soft_finger: 0.005
  soft_model: dexnet
  tangent_frame: dexnet
