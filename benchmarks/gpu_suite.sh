#!/usr/bin/env bash
# The GPU benchmark runs, in stages that each fit one 10-minute device call.
#   bash benchmarks/gpu_suite.sh A   # engine (issue 3 targets) + OWS (issue 4)
#   bash benchmarks/gpu_suite.sh B   # planner (issue 5) + MJX validation (issue 6)
#   bash benchmarks/gpu_suite.sh S   # one short call: engine, OWS, planner
#   bash benchmarks/gpu_suite.sh P   # profile of the engine's misses (issue 3)
#   bash benchmarks/gpu_suite.sh Q   # lane counts / exact-cone buffers (defaults' choice)
#   bash benchmarks/gpu_suite.sh R   # stage Q cut to about 4 minutes
#   bash benchmarks/gpu_suite.sh C   # remaining engine workloads, seed 002, common grasp (issue 7)
#   bash benchmarks/gpu_suite.sh G   # issue 20: CUDA handler tests (pytest -m gpu) + short benchmark
#   bash benchmarks/gpu_suite.sh g   # stage G cut to about 6 minutes
#   bash benchmarks/gpu_suite.sh H   # issue 20: the full CUDA benchmark (all workloads, 10^7 batch)
#   bash benchmarks/gpu_suite.sh K   # issues 23/24: contact + hand planner at GPU scale, MJX validation
#   bash benchmarks/gpu_suite.sh k   # stage K cut to about 5 minutes
#   bash benchmarks/gpu_suite.sh t   # stage k cut to about 4 minutes
#   bash benchmarks/gpu_suite.sh h   # the hand planner alone (about 2.5 minutes)
#   bash benchmarks/gpu_suite.sh M   # stage m with a CUDA handler built beforehand and
#                                    # carried in .gl/cuda/_engine_cuda.so (no nvcc on the device)
# Wheels for what the device image lacks (mujoco, mjx, trimesh, ...) are
# carried in .whl/ and installed with --target; results go to $OUT and
# benchmarks/results/.
set -uo pipefail
STAGE="${1:-A}"
R="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
OUT="${OUT:-$R/benchmarks/results}"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
# The engine-only stages need none of the carried wheels (mujoco, trimesh, ...).
case "$STAGE" in T|U|E|P|Q|R) NEED_WHEELS=0 ;; *) NEED_WHEELS=1 ;; esac
# The engine's CUDA handler is built for the machine's GPU (Hopper here); ON
# makes a missing compiler an error instead of a silent CPU-only build.
# Stages M, K, k and t take the CUDA handler compiled beforehand (no nvcc here).
case "$STAGE" in M|K|k|t|h) export CMAKE_ARGS="-DGQJAX_CUDA=OFF" ;; esac
export CMAKE_ARGS="${CMAKE_ARGS:--DGQJAX_CUDA=ON -DCMAKE_CUDA_ARCHITECTURES=90-real}"
if [ "$NEED_WHEELS" = 1 ] && [ -d "$R/.whl" ] && ls "$R"/.whl/*.whl >/dev/null 2>&1; then
  pip install -q --no-deps --target /tmp/gqjax_wheels "$R"/.whl/*.whl > "$OUT/wheels.log" 2>&1 \
    && echo "wheels installed" || { echo "wheel install failed"; tail -3 "$OUT/wheels.log"; }
  export PYTHONPATH="/tmp/gqjax_wheels${PYTHONPATH:+:$PYTHONPATH}"
fi
# The image's pip may not import scikit-build-core; then the extension is
# built with CMake straight into the source tree (the same CMakeLists.txt).
if python3 -m pip install --no-build-isolation --no-deps -q "$R" > "$OUT/pip.log" 2>&1; then
  echo "gqjax installed"
else
  echo "pip build failed; building the extension with cmake into the source tree"
  tail -3 "$OUT/pip.log"
  { cmake -S "$R" -B /tmp/gqjax_build -G Ninja -DPython_EXECUTABLE="$(command -v python3)" $CMAKE_ARGS \
      && cmake --build /tmp/gqjax_build && cp /tmp/gqjax_build/_*.so "$R/src/gqjax/"; } \
      > "$OUT/cmake.log" 2>&1 && echo "extension built in tree" || tail -5 "$OUT/cmake.log"
  export PYTHONPATH="$R/src${PYTHONPATH:+:$PYTHONPATH}"
fi
# Stage M: the handler compiled beforehand goes beside the installed extension,
# where gqjax.engine.cuda_build.installed_library() looks.
if [[ "$STAGE" =~ ^(M|K|k|t|h)$ ]] && [ -f "$R/.gl/cuda/_engine_cuda.so" ]; then
  D="$(cd /tmp && python3 -c 'import os, gqjax._engine_ext as e; print(os.path.dirname(e.__file__))')"
  cp "$R/.gl/cuda/_engine_cuda.so" "$D/" && echo "carried CUDA handler placed in $D"
fi
# The shared meshes (../shared beside the checkout) travel in .gl/meshes.
if [ -d "$R/.gl/meshes" ] && [ ! -d "$R/../shared/meshes" ]; then
  mkdir -p "$R/../shared" && cp -r "$R/.gl/meshes" "$R/../shared/meshes" && echo "meshes placed"
fi
cd /tmp
export PYTHONUNBUFFERED=1
python3 -c "import jax; from gqjax.engine import ffi, cuda_build; print('devices', jax.devices(), \
'| cuda handler', cuda_build.installed_library(), ffi.available())" 2>&1 | tail -2
run() {  # name timeout command...
  local name="$1" t="$2"; shift 2
  local t0=$(date +%s)
  timeout "$t" "$@" > "$OUT/$name.log" 2>&1
  local rc=$?
  echo "== $name rc=$rc $(( $(date +%s) - t0 )) s"
  tail -18 "$OUT/$name.log"
}
case "$STAGE" in
  A)
    run engine 330 python3 "$R/benchmarks/bench_engine.py" --only l1_m4_k8 exact_l1_m4 exact_linf_m5 \
        --batch 65536 --repeats 3 --pool 16 --name engine
    run ows 200 python3 "$R/benchmarks/bench_ows.py"
    ;;
  E)  # engine targets only (short lease)
    run engine 360 python3 "$R/benchmarks/bench_engine.py" --only l1_m4_k8 exact_l1_m4 exact_linf_m5 \
        --batch 65536 --repeats 3 --pool 16 --name engine
    ;;
  S)  # one call when ~15 device minutes are left: engine targets, OWS, planner
    run engine 290 python3 "$R/benchmarks/bench_engine.py" --only l1_m4_k8 exact_l1_m4 exact_linf_m5 \
        --batch 65536 --repeats 3 --pool 16 --name engine
    run ows 110 python3 "$R/benchmarks/bench_ows.py"
    run planner 130 python3 "$R/benchmarks/bench_planner.py" --no-contacts --budget 110
    ;;
  T)  # engine targets only, for a call of about 6 minutes
    run engine 300 python3 "$R/benchmarks/bench_engine.py" --only l1_m4_k8 exact_l1_m4 exact_linf_m5 \
        --batch 65536 --repeats 2 --pool 16 --name engine
    ;;
  U)  # the two 10^6 targets only, for a call of under 3 minutes
    run engine 150 python3 "$R/benchmarks/bench_engine.py" --only l1_m4_k8 exact_l1_m4 \
        --batch 65536 --repeats 2 --pool 16 --name engine
    ;;
  P)  # profile of the two 10^6 misses (lanes, buffers, device trace, batch size)
    run profile_l1 200 python3 "$R/benchmarks/bench_engine_profile.py" --only l1_m4_k8 \
        --batch 65536 --repeats 2 --batches 262144 1048576 --name engine_profile_l1
    run profile_exact 300 python3 "$R/benchmarks/bench_engine_profile.py" --only exact_l1_m4 \
        --batch 65536 --repeats 2 --name engine_profile_exact
    ;;
  Q)  # lane counts and exact-cone buffers through the public call (defaults' choice);
      # 8192 lanes was the default at 65536 grasps before, 32768 at 262144
    PR="$R/benchmarks/bench_engine_profile.py"
    run tune_l1 90 python3 "$PR" --only l1_m4_k8 --batch 65536 --repeats 2 --no-trace \
        --lanes 512 1024 4096 8192 --name engine_tune_l1
    run tune_l1_big 70 python3 "$PR" --only l1_m4_k8 --batch 262144 --repeats 2 --no-trace \
        --lanes 8192 32768 --name engine_tune_l1_262144
    run tune_exact 150 python3 "$PR" --only exact_l1_m4 --batch 65536 --repeats 2 --no-trace \
        --lanes 8192 --small-facets 0 --public-configs lanes=8192 \
        horizon=256,visible=256 horizon=128,visible=128 \
        capacity=1031,horizon=257,visible=257 --name engine_tune_exact
    run tune_linf5 90 python3 "$PR" --only exact_linf_m5 --batch 65536 --repeats 2 --no-trace \
        --lanes 8192 --small-facets 0 --public-configs horizon=256,visible=256 \
        --name engine_tune_linf5
    ;;
  R)  # stage Q cut to about 4 minutes: the two 10^6 workloads
    PR="$R/benchmarks/bench_engine_profile.py"
    run tune_l1 80 python3 "$PR" --only l1_m4_k8 --batch 65536 --repeats 2 --no-trace \
        --lanes 1024 8192 --name engine_tune_l1
    run tune_exact 150 python3 "$PR" --only exact_l1_m4 --batch 65536 --repeats 2 --no-trace \
        --lanes 8192 --small-facets 0 --public-configs lanes=8192 \
        horizon=256,visible=256 capacity=1031,horizon=257,visible=257 --name engine_tune_exact
    ;;
  G)  # issue 20 in one call: GPU-vs-CPU handler tests, the workloads, the 10^7 batch
    run gpu_tests 150 python3 -m pytest -q -x -m gpu -p no:cacheprovider "$R/tests/test_engine_gpu.py"
    run engine_gpu 200 python3 "$R/benchmarks/bench_engine_gpu.py" --only l1_m4_k8 exact_l1_m4 \
        exact_linf_m5 --sources box mesh --repeats 2 --qhull 16 --big 0 --name engine_gpu
    run engine_gpu_more 90 python3 "$R/benchmarks/bench_engine_gpu.py" --only l1_m4_k32 \
        exact_linf_m3 exact_linf_m4 --sources box --repeats 2 --qhull 8 --big 0 --name engine_gpu_more
    run engine_gpu_big 70 python3 "$R/benchmarks/bench_engine_gpu.py" --only none --big 10000000 \
        --name engine_gpu_big
    ;;
  g)  # stage G cut to about 6 minutes (little device time left)
    run gpu_tests 100 python3 -m pytest -q -x -m gpu -p no:cacheprovider "$R/tests/test_engine_gpu.py"
    run engine_gpu 130 python3 "$R/benchmarks/bench_engine_gpu.py" --only l1_m4_k8 exact_l1_m4 \
        exact_linf_m5 --sources box mesh --repeats 2 --qhull 8 --pool 8 --cpu-batch 4096 --big 0 \
        --name engine_gpu
    run engine_gpu_big 40 python3 "$R/benchmarks/bench_engine_gpu.py" --only none --big 10000000 \
        --name engine_gpu_big
    ;;
  u)  # stage g cut to about 4 minutes
    run gpu_tests 80 python3 -m pytest -q -x -m gpu -p no:cacheprovider "$R/tests/test_engine_gpu.py"
    run engine_gpu 110 python3 "$R/benchmarks/bench_engine_gpu.py" --only l1_m4_k8 exact_l1_m4 \
        exact_linf_m5 --sources box --repeats 2 --qhull 8 --pool 8 --cpu-batch 4096 --big 0 \
        --name engine_gpu
    run engine_gpu_big 30 python3 "$R/benchmarks/bench_engine_gpu.py" --only none --big 10000000 \
        --name engine_gpu_big
    ;;
  m|M)  # the least: GPU-vs-CPU tests and two workloads (about 3 minutes)
    run gpu_tests 60 python3 -m pytest -q -x -m gpu -p no:cacheprovider "$R/tests/test_engine_gpu.py"
    run engine_gpu 60 python3 "$R/benchmarks/bench_engine_gpu.py" --only l1_m4_k8 exact_l1_m4 \
        --sources box --repeats 1 --qhull 4 --pool 4 --cpu-batch 2048 --big 0 --layouts soa \
        --name engine_gpu
    ;;
  K)  # issues 23 and 24 on the GPU: the contact planner (8192 seeds), the hand planner
      # (4096 seeds), MJX validation
    run planner_contacts 150 python3 "$R/benchmarks/bench_planner.py" --gpu --no-anneal --budget 120
    run planner_hand 130 python3 "$R/benchmarks/bench_planner.py" --no-contacts --budget 110 \
        --meshes lemon,box,bottle --name planner_hand_gpu
    run validate 250 python3 "$R/benchmarks/bench_validate.py" --batch 512 --backend mjx \
        --throughput 8192 --throughput-batch 4096 --repeats 2 --compare-equal --budget 220
    ;;
  k)  # stage K cut to about 7 minutes: both planners, MJX throughput on box grasps
    run planner_contacts 100 python3 "$R/benchmarks/bench_planner.py" --gpu --no-anneal --budget 80
    run planner_hand 170 python3 "$R/benchmarks/bench_planner.py" --no-contacts --budget 150 \
        --meshes lemon --name planner_hand_gpu
    run validate 160 python3 "$R/benchmarks/bench_validate.py" --batch 512 --backend mjx \
        --objects box --sets random --throughput 8192 --throughput-batch 4096 --repeats 1 \
        --budget 135 --name validate_gpu_short
    ;;
  t)  # the least for issues 23/24 (about 4.5 minutes): each throughput once
    run planner_contacts 60 python3 "$R/benchmarks/bench_planner.py" --gpu --no-anneal --budget 45
    run planner_hand 90 python3 "$R/benchmarks/bench_planner.py" --no-contacts --budget 75 \
        --meshes lemon --name planner_hand_gpu
    run validate 90 python3 "$R/benchmarks/bench_validate.py" --batch 512 --backend mjx \
        --objects box --sets random --grasps 32 --throughput 8192 --throughput-batch 4096 \
        --repeats 1 --budget 75 --name validate_gpu_short
    ;;
  h)  # the hand planner alone (about 2.5 minutes), for a nearly spent device budget
    run planner_hand 90 python3 "$R/benchmarks/bench_planner.py" --no-contacts --budget 75 \
        --meshes lemon --name planner_hand_gpu
    ;;
  H)  # issue 20: every workload, both sources, CPU baselines, the 10^7 batch
    run engine_gpu 540 python3 "$R/benchmarks/bench_engine_gpu.py" --repeats 3 --name engine_gpu
    ;;
  B)
    run planner 230 python3 "$R/benchmarks/bench_planner.py" --no-contacts
    run validate 230 python3 "$R/benchmarks/bench_validate.py"
    ;;
  C)
    run engine_more 240 python3 "$R/benchmarks/bench_engine.py" --only l1_m4_k32 exact_linf_m3 exact_linf_m4 \
        --batch 65536 --repeats 2 --pool 16 --name engine_more
    run continuous_boundary 150 python3 "$R/benchmarks/bench_continuous_boundary.py" --skip-linf0
    run common_grasp 180 python3 "$R/benchmarks/bench_common_grasp.py"
    ;;
esac
