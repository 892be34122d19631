// _tsplinemm.ibug: the iBUG-68 landmark numbering of core/ibug.h, under the same names.
#include <utility>

#include "bindings.h"
#include "tsplinemm/core/ibug.h"

namespace tsplinemm::python {

void bind_ibug(py::module_& m) {
  py::module_ ibug = m.def_submodule(
      "ibug",
      "The iBUG-68 (Multi-PIE) landmark numbering, 0-based, as the native core names it "
      "(tsplinemm/core/ibug.h). Right and left are the subject's. COUNT = 68; ranges are given "
      "as *_FIRST and *_LAST (inclusive). EYE_CORNERS = (RIGHT_EYE_OUTER, LEFT_EYE_OUTER), the "
      "pair "
      "distances are measured in; FIVE_POINTS = (RIGHT_EYE_INNER, LEFT_EYE_INNER, NOSE_TIP, "
      "MOUTH_RIGHT, MOUTH_LEFT), the five landmarks a scan most often comes with.");
  const std::pair<const char*, int> names[] = {
      {"COUNT", ibug::kCount},
      {"JAW_FIRST", ibug::kJawFirst},
      {"JAW_LAST", ibug::kJawLast},
      {"CHIN", ibug::kChin},
      {"RIGHT_BROW_FIRST", ibug::kRightBrowFirst},
      {"LEFT_BROW_LAST", ibug::kLeftBrowLast},
      {"RIGHT_BROW_INNER", ibug::kRightBrowInner},
      {"LEFT_BROW_INNER", ibug::kLeftBrowInner},
      {"NOSE_BRIDGE_TOP", ibug::kNoseBridgeTop},
      {"NOSE_TIP", ibug::kNoseTip},
      {"NOSE_BOTTOM", ibug::kNoseBottom},
      {"RIGHT_NOSTRIL", ibug::kRightNostril},
      {"LEFT_NOSTRIL", ibug::kLeftNostril},
      {"RIGHT_EYE_OUTER", ibug::kRightEyeOuter},
      {"RIGHT_EYE_INNER", ibug::kRightEyeInner},
      {"LEFT_EYE_INNER", ibug::kLeftEyeInner},
      {"LEFT_EYE_OUTER", ibug::kLeftEyeOuter},
      {"RIGHT_EYE_FIRST", ibug::kRightEyeFirst},
      {"RIGHT_EYE_LAST", ibug::kRightEyeLast},
      {"LEFT_EYE_FIRST", ibug::kLeftEyeFirst},
      {"LEFT_EYE_LAST", ibug::kLeftEyeLast},
      {"RIGHT_LOWER_LID_FIRST", ibug::kRightLowerLidFirst},
      {"RIGHT_LOWER_LID_LAST", ibug::kRightLowerLidLast},
      {"LEFT_LOWER_LID_FIRST", ibug::kLeftLowerLidFirst},
      {"LEFT_LOWER_LID_LAST", ibug::kLeftLowerLidLast},
      {"MOUTH_RIGHT", ibug::kMouthRight},
      {"MOUTH_LEFT", ibug::kMouthLeft},
      {"UPPER_LIP_TOP", ibug::kUpperLipTop},
      {"LOWER_LIP_BOTTOM", ibug::kLowerLipBottom},
      {"OUTER_LIP_FIRST", ibug::kOuterLipFirst},
      {"OUTER_LIP_LAST", ibug::kOuterLipLast},
      {"INNER_LIP_FIRST", ibug::kInnerLipFirst},
      {"INNER_LIP_LAST", ibug::kInnerLipLast},
      {"INNER_UPPER_LIP", ibug::kInnerUpperLip},
      {"INNER_LOWER_LIP", ibug::kInnerLowerLip},
  };
  for (const auto& [name, index] : names) ibug.attr(name) = index;
  ibug.attr("EYE_CORNERS") = py::make_tuple(ibug::kRightEyeOuter, ibug::kLeftEyeOuter);
  ibug.attr("FIVE_POINTS") = py::make_tuple(ibug::kRightEyeInner, ibug::kLeftEyeInner,
                                            ibug::kNoseTip, ibug::kMouthRight, ibug::kMouthLeft);
}

}  // namespace tsplinemm::python
