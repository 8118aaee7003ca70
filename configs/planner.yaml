# Planner settings (gqjax plan / gqjax demo).
plan:
  hand: three_finger   # built-in: three_finger, parallel_jaw; or an MJCF path; or "contacts"
  object: cylinder     # built-in object when no mesh is given
  n_contacts: 3        # for hand: contacts (fingertip-level planning)
  num_seeds: 256
  steps: 200
  seed: 0
model:
  friction: 0.5
  cone: exact
  norm: l1
  torque_scale: radius
  center: com
