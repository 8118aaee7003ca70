# Benchmark suites for `gqjax bench` (engine throughput on this machine).
# name: [contacts m, cone, norm, friction, tol]
suites:
  quick:
    batch: 256
    workloads:
      l1_m4_k8: [4, 8, l1, 0.5, null]
      exact_l1_m4: [4, exact, l1, 0.5, 1.0e-4]
  engine:
    batch: 65536
    workloads:
      l1_m4_k8: [4, 8, l1, 0.5, null]
      l1_m4_k32: [4, 32, l1, 0.5, null]
      exact_l1_m4: [4, exact, l1, 0.5, 1.0e-4]
      exact_linf_m3: [3, exact, linf, 0.3, 1.0e-4]
      exact_linf_m4: [4, exact, linf, 0.3, 1.0e-4]
      exact_linf_m5: [5, exact, linf, 0.3, 1.0e-4]
