#pragma once
// Field parsing shared by the text readers (obj.cpp, ascii PLY in ply.cpp, stl.cpp; landmarks.cpp),
// so every text format takes the same number forms and refuses the same malformed ones.
#include <charconv>
#include <string_view>
#include <system_error>

#include "tsplinemm/io/text.h"

namespace tsplinemm::io {

enum class FieldResult { kOk, kNotANumber, kOutOfRange };

// The whole field as one number (from_chars: locale-independent, correctly rounded). Unlike
// strtod/atof, which stop at the first bad character and return what they had, a field with
// anything after the number ("1.5abc", "1,5", "0x1p4" for a double, "1.5" for an integer) is
// refused. One leading '+' is allowed (some writers print it; from_chars refuses it). Values
// beyond the type's range are refused too: from_chars leaves `value` unset for them. "nan" and
// "inf" parse as doubles: callers check finiteness where it matters.
template <typename T>
FieldResult parse_field(std::string_view field, T* value) {
  if (!field.empty() && field[0] == '+') {
    field.remove_prefix(1);
    if (!field.empty() && (field[0] == '+' || field[0] == '-')) return FieldResult::kNotANumber;
  }
  const auto [end, error] = std::from_chars(field.data(), field.data() + field.size(), *value);
  if (field.empty() || end != field.data() + field.size()) return FieldResult::kNotANumber;
  if (error == std::errc::result_out_of_range) return FieldResult::kOutOfRange;
  return error == std::errc() ? FieldResult::kOk : FieldResult::kNotANumber;
}

template <typename T>
bool parse_whole(std::string_view field, T* value) {
  return parse_field(field, value) == FieldResult::kOk;
}

}  // namespace tsplinemm::io
