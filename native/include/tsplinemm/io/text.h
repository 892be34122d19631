#pragma once
// Text helpers shared by the readers and the command line's scan lists.
#include <string_view>

namespace tsplinemm::io {

/// The text without a leading UTF-8 byte order mark (EF BB BF): some Windows editors and
/// exporters begin UTF-8 text with one, and a reader that does not drop it sees it as part of
/// the first word.
inline std::string_view strip_utf8_bom(std::string_view text) {
  if (text.compare(0, 3, "\xEF\xBB\xBF") == 0) text.remove_prefix(3);
  return text;
}

}  // namespace tsplinemm::io
