#pragma once
// The iBUG-68 (Multi-PIE) landmark numbering, 0-based, named once for the code that picks out
// particular points. "Right" and "left" are the subject's: the right eye is the one at the
// smaller image x of a frontal photo. The Python module exports the same names as _tsplinemm.ibug.

namespace tsplinemm::ibug {

constexpr int kCount = 68;  ///< landmarks 0..67

constexpr int kJawFirst = 0, kJawLast = 16;  ///< the jaw line, from the right ear to the left
constexpr int kChin = 8;                     ///< the jaw line's midpoint
constexpr int kRightBrowFirst = 17, kLeftBrowLast = 26;  ///< the brows, 17..21 and 22..26
constexpr int kRightBrowInner = 21, kLeftBrowInner = 22;
constexpr int kNoseBridgeTop = 27;                    ///< the start of the nose bridge 27..30
constexpr int kNoseTip = 30;                          ///< the end of the nose bridge 27..30
constexpr int kNoseBottom = 33;                       ///< the midpoint of the nostrils' line 31..35
constexpr int kRightNostril = 31, kLeftNostril = 35;  ///< the ends of the nostrils' line

constexpr int kRightEyeOuter = 36, kRightEyeInner = 39;  ///< the right eye's corners (36..41)
constexpr int kLeftEyeInner = 42, kLeftEyeOuter = 45;    ///< the left eye's corners (42..47)
constexpr int kRightEyeFirst = 36, kRightEyeLast = 41;
constexpr int kLeftEyeFirst = 42, kLeftEyeLast = 47;
constexpr int kRightLowerLidFirst = 40, kRightLowerLidLast = 41;  ///< the right lower lid
constexpr int kLeftLowerLidFirst = 46, kLeftLowerLidLast = 47;    ///< the left lower lid

constexpr int kMouthRight = 48, kMouthLeft = 54;         ///< the mouth corners
constexpr int kUpperLipTop = 51;                         ///< the outer upper lip's midpoint
constexpr int kLowerLipBottom = 57;                      ///< the outer lower lip's midpoint
constexpr int kOuterLipFirst = 48, kOuterLipLast = 59;   ///< the outer lip line
constexpr int kInnerLipFirst = 60, kInnerLipLast = 67;   ///< the inner lip line
constexpr int kInnerUpperLip = 62, kInnerLowerLip = 66;  ///< the inner lip line's midpoints

}  // namespace tsplinemm::ibug
