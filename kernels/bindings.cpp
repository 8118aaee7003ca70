// nanobind bindings of the reference (pqh.hpp).  No logic lives here: each
// function converts arrays and calls the C++ API.  Validation of shapes,
// dtypes and finiteness is done in gqjax/reference.py (the only importer);
// nanobind itself rejects arrays that are not C-contiguous float64 (n, d).
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/vector.h>

#include "pqh.hpp"

namespace nb = nanobind;

using Points = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;

NB_MODULE(_reference_ext, m) {
  m.doc() = "Exact partial-quickhull grasp-quality reference (seed 000); use gqjax.reference.";

  nb::class_<gqref::Result>(m, "Result")
      .def_ro("value", &gqref::Result::value)
      .def_ro("force_closure", &gqref::Result::force_closure)
      .def_ro("status", &gqref::Result::status)
      .def_ro("points_processed", &gqref::Result::points_processed)
      .def_ro("hyperplanes", &gqref::Result::hyperplanes)
      .def_ro("iterations", &gqref::Result::iterations)
      .def_ro("facets", &gqref::Result::facets)
      .def_ro("distance_iterations", &gqref::Result::distance_iterations)
      .def_ro("repairs", &gqref::Result::repairs)
      .def_ro("skipped", &gqref::Result::skipped)
      .def_ro("hidden", &gqref::Result::hidden)
      .def_ro("rank", &gqref::Result::rank)
      .def_ro("scale", &gqref::Result::scale)
      .def_ro("tolerance", &gqref::Result::tolerance)
      .def_ro("seconds", &gqref::Result::seconds)
      .def_ro("direction", &gqref::Result::direction);

  nb::class_<gqref::HullExport>(m, "HullExport")
      .def_ro("d", &gqref::HullExport::d)
      .def_ro("normals", &gqref::HullExport::normals)
      .def_ro("offsets", &gqref::HullExport::offsets)
      .def_ro("vertices", &gqref::HullExport::vertices)
      .def_ro("result", &gqref::HullExport::result);

  nb::class_<gqref::MinNormOut>(m, "MinNormOut")
      .def_ro("x", &gqref::MinNormOut::x)
      .def_ro("norm", &gqref::MinNormOut::norm)
      .def_ro("lower", &gqref::MinNormOut::lower)
      .def_ro("iterations", &gqref::MinNormOut::iterations)
      .def_ro("inside", &gqref::MinNormOut::inside)
      .def_ro("converged", &gqref::MinNormOut::converged)
      .def_ro("stalled", &gqref::MinNormOut::stalled)
      .def_ro("corral", &gqref::MinNormOut::corral)
      .def_ro("weights", &gqref::MinNormOut::weights);

  m.attr("STATUS_CONVERGED") = gqref::kConverged;
  m.attr("STATUS_NOT_FORCE_CLOSURE") = gqref::kNotForceClosure;
  m.attr("STATUS_DEGENERATE") = gqref::kDegenerate;
  m.attr("STATUS_MAX_ITERATIONS") = gqref::kMaxIterations;
  m.attr("STATUS_CAPACITY") = gqref::kCapacity;
  m.attr("MAX_DIM") = gqref::kMaxDim;
  m.attr("DIST_TOL_ULPS_PER_DIM") = gqref::kDistUlpsPerDim;
  m.attr("MAX_FACETS") = gqref::kMaxFacets;

  m.def(
      "gws_quality",
      [](Points p, bool partial) {
        return gqref::gws_quality(p.data(), static_cast<int>(p.shape(0)),
                                  static_cast<int>(p.shape(1)), partial);
      },
      nb::arg("points"), nb::arg("partial"), nb::call_guard<nb::gil_scoped_release>());
  m.def(
      "ows_quality",
      [](Points p, Points ows, bool brute_force) {
        return gqref::ows_quality(p.data(), static_cast<int>(p.shape(0)),
                                  static_cast<int>(p.shape(1)), ows.data(),
                                  static_cast<int>(ows.shape(0)), static_cast<int>(ows.shape(1)),
                                  brute_force);
      },
      nb::arg("points"), nb::arg("ows"), nb::arg("brute_force"),
      nb::call_guard<nb::gil_scoped_release>());
  m.def(
      "full_hull",
      [](Points p) {
        return gqref::full_hull(p.data(), static_cast<int>(p.shape(0)),
                                static_cast<int>(p.shape(1)));
      },
      nb::arg("points"), nb::call_guard<nb::gil_scoped_release>());
  m.def(
      "min_norm_point",
      [](Points p) {
        return gqref::min_norm_point(p.data(), static_cast<int>(p.shape(0)),
                                     static_cast<int>(p.shape(1)));
      },
      nb::arg("points"), nb::call_guard<nb::gil_scoped_release>());
  m.def(
      "distance_tolerance",
      [](Points p) {
        return gqref::distance_tolerance(p.data(), static_cast<int>(p.shape(0)),
                                         static_cast<int>(p.shape(1)));
      },
      nb::arg("points"));
}
