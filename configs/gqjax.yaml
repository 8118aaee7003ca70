# gqjax's own defaults (what every command uses without --config).
# Units: metres.  Normals point into the object.  Torque is s * (p - c) x f.
model:
  friction: 0.5
  cone: exact          # "exact" (circular cone, certified bounds) or an int k (k-edge inscribed pyramid)
  norm: l1             # l1: conv(union); linf: Minkowski sum; linf0: sum of conv({0} U D_i)
  torque_scale: radius # GraspIt!'s 1 / max |v - c|; or a number
  center: com          # mesh centre of mass (centroid + warning if not watertight); or [x, y, z]
  soft_finger: null    # torsional friction gamma (|tau_n| <= gamma f_n), or null
solver:
  tol: null            # relative gap for exact cones; null = dtype default (1e-4 f32, 1e-7 f64)
  max_iters: null      # null = engine default
