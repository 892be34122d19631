#include "tsplinemm/fit/fit_options.h"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "tsplinemm/model/morphable_model.h"

namespace tsplinemm::fit {
namespace {

std::string range_text(const Range& r) {
  std::ostringstream s;
  if (std::isinf(r.max))
    s << "at least " << r.min;
  else
    s << "in [" << r.min << ", " << r.max << "]";
  return s.str();
}

void check_number(const std::string& path, double value, const Range& range) {
  if (!std::isfinite(value)) throw Error("fit option '" + path + "' must be a finite number");
  if (value < range.min || value > range.max) {
    std::ostringstream got;
    got << value;
    throw Error("fit option '" + path + "' must be " + range_text(range) + " (got " + got.str() +
                ")");
  }
}

// Walks one options struct of the tree, checking each field against its table entry.
template <class S>
struct Validator {
  const S& options;
  std::string prefix;

  void check(const std::string& path, bool, const Range&) const {}
  void check(const std::string& path, FitMethod, const Range&) const {}
  void check(const std::string& path, int value, const Range& range) const {
    check_number(path, value, range);
  }
  void check(const std::string& path, double value, const Range& range) const {
    check_number(path, value, range);
  }
  void check(const std::string& path, const std::vector<double>& values, const Range& range) const {
    for (double value : values) check_number(path, value, range);
  }
  void check(const std::string& path, const std::vector<std::string>& units, const Range&) const {
    const std::vector<std::string>& names = model::shape_unit_names();
    for (const std::string& unit : units)
      if (std::find(names.begin(), names.end(), unit) == names.end())
        throw Error("fit option '" + path + "': '" + unit +
                    "' is not a shape unit (A, B1, B2, C, D1, D2, E, F, G)");
  }
  void check(const std::string& path, const Eigen::Vector3d& value, const Range&) const {
    if (!value.allFinite() || value.norm() == 0)
      throw Error("fit option '" + path + "' must be a finite, non-zero vector");
  }

  template <class M>
  void field(const char* name, M S::*member, const Range& range, const char*) const {
    check(prefix + name, options.*member, range);
  }
  template <class G>
  void group(const char* name, G S::*member, const char*) const {
    Validator<G> inner{options.*member, prefix + name + "."};
    describe_options(inner, Of<G>{});
  }
};

}  // namespace

std::string range_description(const Range& range) {
  return range_text(range);
}

void report_progress(const FitOptions& options, const std::string& stage, double fraction) {
  if (options.progress && !options.progress(stage, fraction)) throw Cancelled();
}

void validate(const FitOptions& options) {
  Validator<FitOptions> v{options, ""};
  describe_options(v, Of<FitOptions>{});
}

FitMethod fit_method_from_name(const std::string& name) {
  if (name == "tsmm-ref") return FitMethod::tsmm_ref;
  if (name == "tsmm-su") return FitMethod::tsmm_su;
  if (name == "3dmm-global") return FitMethod::global_3dmm;
  if (name == "3dmm-segments") return FitMethod::segments_3dmm;
  throw Error("unknown method '" + name +
              "' (use tsmm-ref, tsmm-su, 3dmm-global or 3dmm-segments)");
}

std::string fit_method_name(FitMethod m) {
  switch (m) {
    case FitMethod::tsmm_ref:
      return "tsmm-ref";
    case FitMethod::tsmm_su:
      return "tsmm-su";
    case FitMethod::global_3dmm:
      return "3dmm-global";
    case FitMethod::segments_3dmm:
      return "3dmm-segments";
  }
  return "?";
}

}  // namespace tsplinemm::fit
