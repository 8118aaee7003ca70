# gqjax demo: small enough for a CPU-only laptop (< 3 min including compiles).
plan:
  hand: three_finger
  object: cylinder
  num_seeds: 32
  steps: 200
  seed: 0
model:
  friction: 0.5
  cone: 8
  norm: l1
  torque_scale: radius
  center: com
