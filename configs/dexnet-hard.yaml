# Dex-Net's ferrari_canny_L1 with soft fingers off (hard point contacts):
# otherwise as configs/dexnet.yaml.  Mirrors gqjax.peers.PRESETS["dexnet-hard"].
peer: dexnet
model:
  friction: 0.5
  cone: 8
  norm: l1
  torque_scale: 1000.0
  center: com
  soft_finger: null
  soft_model: dexnet
  tangent_frame: dexnet
