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
  target_include_directories(_engine_ext PRIVATE "${GQJAX_FFI_INCLUDE}" kernels/engine)
  find_package(Threads REQUIRED)
  target_link_libraries(_engine_ext PRIVATE Threads::Threads)
  if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    target_compile_options(_engine_ext PRIVATE $<$<CONFIG:Release>:-O3> -ffp-contract=off)
  endif()
  install(TARGETS _engine_ext LIBRARY DESTINATION gqjax)
else()
  message(WARNING "jaxlib's XLA FFI headers not found: building without the compiled "
                  "engine (gqjax uses its pure-JAX backend)")
endif()

# The YAML presets (configs/) ship inside the package so that the installed
# CLI finds them (gqjax.cli.config_dirs).
install(DIRECTORY configs/ DESTINATION gqjax/configs FILES_MATCHING PATTERN "*.yaml")
