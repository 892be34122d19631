#include "tsplinemm/model/blendshape_names.h"

#include <algorithm>
#include <cctype>
#include <map>

#include "tsplinemm/core/error.h"

namespace tsplinemm::model {
namespace {

// ARKit name -> ICT-FaceKit expressions, in Apple's order. ICT-FaceKit names its expressions
// after ARKit's with "_L" / "_R" for "Left" / "Right", and splits browInnerUp and cheekPuff.
const std::vector<std::pair<std::string, std::vector<std::string>>>& table() {
  static const std::vector<std::pair<std::string, std::vector<std::string>>> rows = {
      {"eyeBlinkLeft", {"eyeBlink_L"}},
      {"eyeLookDownLeft", {"eyeLookDown_L"}},
      {"eyeLookInLeft", {"eyeLookIn_L"}},
      {"eyeLookOutLeft", {"eyeLookOut_L"}},
      {"eyeLookUpLeft", {"eyeLookUp_L"}},
      {"eyeSquintLeft", {"eyeSquint_L"}},
      {"eyeWideLeft", {"eyeWide_L"}},
      {"eyeBlinkRight", {"eyeBlink_R"}},
      {"eyeLookDownRight", {"eyeLookDown_R"}},
      {"eyeLookInRight", {"eyeLookIn_R"}},
      {"eyeLookOutRight", {"eyeLookOut_R"}},
      {"eyeLookUpRight", {"eyeLookUp_R"}},
      {"eyeSquintRight", {"eyeSquint_R"}},
      {"eyeWideRight", {"eyeWide_R"}},
      {"jawForward", {"jawForward"}},
      {"jawLeft", {"jawLeft"}},
      {"jawRight", {"jawRight"}},
      {"jawOpen", {"jawOpen"}},
      {"mouthClose", {"mouthClose"}},
      {"mouthFunnel", {"mouthFunnel"}},
      {"mouthPucker", {"mouthPucker"}},
      {"mouthLeft", {"mouthLeft"}},
      {"mouthRight", {"mouthRight"}},
      {"mouthSmileLeft", {"mouthSmile_L"}},
      {"mouthSmileRight", {"mouthSmile_R"}},
      {"mouthFrownLeft", {"mouthFrown_L"}},
      {"mouthFrownRight", {"mouthFrown_R"}},
      {"mouthDimpleLeft", {"mouthDimple_L"}},
      {"mouthDimpleRight", {"mouthDimple_R"}},
      {"mouthStretchLeft", {"mouthStretch_L"}},
      {"mouthStretchRight", {"mouthStretch_R"}},
      {"mouthRollLower", {"mouthRollLower"}},
      {"mouthRollUpper", {"mouthRollUpper"}},
      {"mouthShrugLower", {"mouthShrugLower"}},
      {"mouthShrugUpper", {"mouthShrugUpper"}},
      {"mouthPressLeft", {"mouthPress_L"}},
      {"mouthPressRight", {"mouthPress_R"}},
      {"mouthLowerDownLeft", {"mouthLowerDown_L"}},
      {"mouthLowerDownRight", {"mouthLowerDown_R"}},
      {"mouthUpperUpLeft", {"mouthUpperUp_L"}},
      {"mouthUpperUpRight", {"mouthUpperUp_R"}},
      {"browDownLeft", {"browDown_L"}},
      {"browDownRight", {"browDown_R"}},
      {"browInnerUp", {"browInnerUp_L", "browInnerUp_R"}},
      {"browOuterUpLeft", {"browOuterUp_L"}},
      {"browOuterUpRight", {"browOuterUp_R"}},
      {"cheekPuff", {"cheekPuff_L", "cheekPuff_R"}},
      {"cheekSquintLeft", {"cheekSquint_L"}},
      {"cheekSquintRight", {"cheekSquint_R"}},
      {"noseSneerLeft", {"noseSneer_L"}},
      {"noseSneerRight", {"noseSneer_R"}},
      {"tongueOut", {}},
  };
  return rows;
}

// ICT-FaceKit expressions no ARKit shape uses (in its folder, not in its fitting set).
const std::vector<std::string>& ict_only() {
  static const std::vector<std::string> names = {"cheekRaiser_L", "cheekRaiser_R", "PupilDilate_L",
                                                 "PupilDilate_R"};
  return names;
}

// Every spelling -> what it stands for.
const std::map<std::string, NamedShape>& spellings() {
  static const std::map<std::string, NamedShape> out = [] {
    std::map<std::string, NamedShape> m;
    for (const auto& [arkit, sources] : table()) {
      m[arkit] = {arkit, sources};
      m[capitalised(arkit)] = {arkit, sources};
      for (const std::string& ict : sources)
        if (sources.size() == 1)
          m[ict] = {arkit, sources};
        else
          m[ict] = {"", {ict}};  // a half: its own expression, no ARKit shape alone
    }
    for (const std::string& ict : ict_only()) m[ict] = {"", {ict}};
    return m;
  }();
  return out;
}

std::string side_word(const std::string& ict) {
  return ict.size() > 2 && ict.compare(ict.size() - 2, 2, "_R") == 0 ? "right" : "left";
}

}  // namespace

NameStyle name_style_from_name(const std::string& name) {
  if (name == "arkit") return NameStyle::arkit;
  if (name == "ict") return NameStyle::ict;
  if (name == "capitalised") return NameStyle::capitalised;
  throw Error("unknown naming style '" + name + "' (styles: arkit, ict, capitalised)");
}

const char* name_style_name(NameStyle style) {
  switch (style) {
    case NameStyle::ict:
      return "ict";
    case NameStyle::capitalised:
      return "capitalised";
    default:
      return "arkit";
  }
}

const std::vector<std::string>& arkit_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> out;
    for (const auto& row : table()) out.push_back(row.first);
    return out;
  }();
  return names;
}

const std::vector<std::string>& ict_sources(const std::string& arkit_name) {
  for (const auto& row : table())
    if (row.first == arkit_name) return row.second;
  throw Error("'" + arkit_name + "' is not one of ARKit's 52 blend-shape names");
}

std::string capitalised(const std::string& arkit_name) {
  std::string out = arkit_name;
  if (!out.empty()) out[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(out[0])));
  return out;
}

std::vector<BlendShapeKey> blendshape_keys(const std::vector<std::string>& expression_names,
                                           NameStyle style) {
  auto index_of = [&](const std::string& name) {
    const auto it = std::find(expression_names.begin(), expression_names.end(), name);
    return it == expression_names.end() ? -1 : static_cast<int>(it - expression_names.begin());
  };
  std::vector<BlendShapeKey> keys;
  if (style == NameStyle::ict) {
    for (int e = 0; e < static_cast<int>(expression_names.size()); ++e)
      keys.push_back({expression_names[e], shape_of_name(expression_names[e]).arkit, {e}});
    return keys;
  }
  std::vector<bool> used(expression_names.size(), false);
  int made = 0;
  for (const auto& [arkit, sources] : table()) {
    if (sources.empty()) continue;
    BlendShapeKey key{style == NameStyle::capitalised ? capitalised(arkit) : arkit, arkit, {}};
    for (const std::string& source : sources)
      if (const int e = index_of(source); e >= 0) key.expressions.push_back(e);
    if (key.expressions.size() != sources.size()) continue;
    for (const int e : key.expressions) used[e] = true;
    keys.push_back(key);
    ++made;
  }
  // tongueOut (last in Apple's order) completes a model that makes the 51 others.
  if (made == static_cast<int>(table().size()) - 1)
    keys.push_back({style == NameStyle::capitalised ? capitalised("tongueOut") : "tongueOut",
                    "tongueOut",
                    {}});
  for (int e = 0; e < static_cast<int>(expression_names.size()); ++e)
    if (!used[e]) keys.push_back({expression_names[e], "", {e}});
  return keys;
}

std::string expression_label(const std::string& ict_name, NameStyle style) {
  if (style == NameStyle::ict) return ict_name;
  const auto it = spellings().find(ict_name);
  if (it == spellings().end()) return ict_name;
  const NamedShape& shape = it->second;
  if (!shape.arkit.empty())
    return style == NameStyle::capitalised ? capitalised(shape.arkit) : shape.arkit;
  for (const auto& [arkit, sources] : table())  // a half of a combined ARKit shape
    if (sources.size() > 1 && std::count(sources.begin(), sources.end(), ict_name))
      return (style == NameStyle::capitalised ? capitalised(arkit) : arkit) + " (" +
             side_word(ict_name) + " half)";
  return ict_name;
}

NamedShape shape_of_name(const std::string& name) {
  const auto it = spellings().find(name);
  return it == spellings().end() ? NamedShape{} : it->second;
}

}  // namespace tsplinemm::model
