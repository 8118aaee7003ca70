# Builds gqjax._reference_ext, the exact partial-quickhull CPU reference
# (kernels/, seed 000), with nanobind.  Driven by scikit-build-core through
# pyproject.toml:  pip install .   /   pip install --no-build-isolation -e .
cmake_minimum_required(VERSION 3.18...3.31)
project(gqjax_reference LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)

# nanobind ships its CMake package inside the Python module.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE nanobind_ROOT)
find_package(nanobind CONFIG REQUIRED)

# NB_STATIC: link nanobind's runtime into the module; NOMINSIZE: optimise for
# speed (nanobind defaults to -Os for bindings).
nanobind_add_module(_reference_ext NB_STATIC NOMINSIZE
  kernels/bindings.cpp
  kernels/pqh.cpp)

# Portable optimisation only: no -march=native (CI and the GPU host differ).
# -ffp-contract=off keeps the rounding of dot products independent of whether
# the compiler fuses multiply-adds, so results are bit-reproducible across
# machines with and without FMA.
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(_reference_ext PRIVATE
    $<$<CONFIG:Release>:-O3> -ffp-contract=off -Wall -Wextra)
elseif(MSVC)
  target_compile_options(_reference_ext PRIVATE /O2 /fp:precise)
endif()

install(TARGETS _reference_ext LIBRARY DESTINATION gqjax)

# gqjax._engine_ext: the engine's per-grasp solver (kernels/engine/) as XLA
# FFI handlers.  The FFI headers ship with jaxlib (a build requirement in
# pyproject.toml); without them only the pure-JAX backend is available.
execute_process(
  COMMAND "${Python_EXECUTABLE}" -c
    "import os, jaxlib; print(os.path.join(os.path.dirname(jaxlib.__file__), 'include'))"
  OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE GQJAX_FFI_INCLUDE
  RESULT_VARIABLE GQJAX_FFI_FOUND ERROR_QUIET)
if(GQJAX_FFI_FOUND EQUAL 0 AND EXISTS "${GQJAX_FFI_INCLUDE}/xla/ffi/api/ffi.h")
  nanobind_add_module(_engine_ext NB_STATIC NOMINSIZE
    kernels/engine/bindings.cpp
    kernels/engine/ffi_cpu.cpp)
  target_include_directories(_engine_ext SYSTEM PRIVATE "${GQJAX_FFI_INCLUDE}")
  target_include_directories(_engine_ext PRIVATE kernels/engine)
  find_package(Threads REQUIRED)
  target_link_libraries(_engine_ext PRIVATE Threads::Threads)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(_engine_ext PRIVATE $<$<CONFIG:Release>:-O3> -ffp-contract=off)
  endif()
  install(TARGETS _engine_ext LIBRARY DESTINATION gqjax)

  # The CUDA handler (kernels/engine/ffi_cuda.cu, the same solver templates):
  # a plain shared library whose FFI symbols gqjax.engine.ffi loads, built
  # when a CUDA compiler is found (GQJAX_CUDA=AUTO), required with ON,
  # skipped with OFF.  Its sources also ship in the wheel, so that
  # gqjax.engine.cuda_build can compile it on first GPU use with the
  # nvidia-cuda-nvcc wheel of the [cuda] extra.
  set(GQJAX_CUDA AUTO CACHE STRING "Build the engine's CUDA handler: AUTO, ON or OFF")
  install(FILES kernels/engine/ffi_cuda.cu kernels/engine/ffi_common.hpp
                kernels/engine/handler.hpp kernels/engine/solver.hpp kernels/engine/support.hpp
                kernels/engine/twice_double.hpp
          DESTINATION gqjax/engine/csrc)
  if(NOT GQJAX_CUDA STREQUAL "OFF")
    if(NOT DEFINED CMAKE_CUDA_COMPILER AND NOT DEFINED ENV{CUDACXX})
      execute_process(
        COMMAND "${Python_EXECUTABLE}" "${CMAKE_CURRENT_SOURCE_DIR}/src/gqjax/engine/cuda_build.py" --nvcc
        OUTPUT_STRIP_TRAILING_WHITESPACE OUTPUT_VARIABLE GQJAX_NVCC ERROR_QUIET)
      if(GQJAX_NVCC)
        set(CMAKE_CUDA_COMPILER "${GQJAX_NVCC}")
      endif()
    endif()
    include(CheckLanguage)
    check_language(CUDA)
    if(CMAKE_CUDA_COMPILER)
      if(NOT DEFINED CMAKE_CUDA_ARCHITECTURES)
        # Ampere and Hopper machine code, plus Hopper PTX for newer GPUs.
        set(CMAKE_CUDA_ARCHITECTURES "80-real;90-real;90-virtual")
      endif()
      enable_language(CUDA)
      set(CMAKE_CUDA_STANDARD 17)
      add_library(_engine_cuda MODULE kernels/engine/ffi_cuda.cu)
      set_target_properties(_engine_cuda PROPERTIES PREFIX "" SUFFIX ".so"
                            CUDA_RUNTIME_LIBRARY Static)
      target_include_directories(_engine_cuda SYSTEM PRIVATE "${GQJAX_FFI_INCLUDE}")
      target_include_directories(_engine_cuda PRIVATE kernels/engine)
      # No fused multiply-adds, as the CPU build (-ffp-contract=off): the two
      # handlers round alike and agree row for row.
      target_compile_options(_engine_cuda PRIVATE $<$<COMPILE_LANGUAGE:CUDA>:-fmad=false>)
      install(TARGETS _engine_cuda LIBRARY DESTINATION gqjax)
      message(STATUS "gqjax: building the CUDA engine handler with ${CMAKE_CUDA_COMPILER}")
    elseif(GQJAX_CUDA STREQUAL "ON")
      message(FATAL_ERROR "GQJAX_CUDA=ON but no CUDA compiler was found")
    else()
      message(STATUS "gqjax: no CUDA compiler; the CUDA engine handler is not built")
    endif()
  endif()
else()
  message(WARNING "jaxlib's XLA FFI headers not found: building without the compiled "
                  "engine (gqjax uses its pure-JAX backend)")
endif()

# The YAML presets (configs/) ship inside the package so that the installed
# CLI finds them (gqjax.cli.config_dirs).
install(DIRECTORY configs/ DESTINATION gqjax/configs FILES_MATCHING PATTERN "*.yaml")
