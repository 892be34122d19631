#pragma once
// Apple ARKit's 52 blend-shape names (ARFaceAnchor.BlendShapeLocation), the ICT-FaceKit
// expressions that make each of them, and the naming styles of a face's shape keys: ARKit
// ("eyeBlinkLeft"), ICT-FaceKit ("eyeBlink_L") and the capitalised curve names of Live Link Face
// and some engines ("EyeBlinkLeft").
#include <string>
#include <vector>

namespace tsplinemm::model {

enum class NameStyle { arkit, ict, capitalised };

/// "arkit" | "ict" | "capitalised"; throws Error naming the three otherwise.
NameStyle name_style_from_name(const std::string& name);
const char* name_style_name(NameStyle style);

/// The 52 ARKit names in Apple's documented order (left eye, right eye, mouth and jaw, brows,
/// cheeks and nose, tongue).
const std::vector<std::string>& arkit_names();

/// The ICT-FaceKit expressions that make an ARKit shape, all at weight 1: one for most,
/// both halves for browInnerUp and cheekPuff, none for tongueOut (ICT-FaceKit has no tongue
/// shape). Throws Error for a name that is not one of the 52.
const std::vector<std::string>& ict_sources(const std::string& arkit_name);

/// "eyeBlinkLeft" -> "EyeBlinkLeft".
std::string capitalised(const std::string& arkit_name);

/// One shape key made from a model's expressions.
struct BlendShapeKey {
  std::string name;              ///< in the naming style asked for
  std::string arkit;             ///< its ARKit name; empty for an expression ARKit does not name
  std::vector<int> expressions;  ///< the model expressions (indices) in it at weight 1
};

/// The shape keys of a model with these expressions (ICT-FaceKit names), named in a style.
/// ARKit and capitalised: the ARKit shapes whose ICT sources the model all has, in Apple's
/// order, with tongueOut (no expression) when the model makes every other one; then the model's
/// expressions no ARKit shape uses, under their ICT names. ICT: one key per expression, in the
/// model's order.
std::vector<BlendShapeKey> blendshape_keys(const std::vector<std::string>& expression_names,
                                           NameStyle style);

/// The name of one model expression (a β slider) in a style: the ARKit (or capitalised) name of
/// the shape it makes alone; a half of browInnerUp / cheekPuff as "browInnerUp (left half)";
/// in the ICT style, or without an ARKit shape, its ICT name.
std::string expression_label(const std::string& ict_name, NameStyle style);

/// What a name of any style stands for: its ARKit name (empty when none) and the ICT-FaceKit
/// expressions in it. Case-sensitive per style ("EyeBlinkLeft", "eyeBlinkLeft" and
/// "eyeBlink_L" are the same shape; "eyeblinkleft" is none). Unknown names: both empty.
struct NamedShape {
  std::string arkit;
  std::vector<std::string> expressions;
};
NamedShape shape_of_name(const std::string& name);

}  // namespace tsplinemm::model
