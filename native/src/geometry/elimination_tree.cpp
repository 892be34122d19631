#include "tsplinemm/geometry/elimination_tree.h"

namespace tsplinemm::geometry {

std::vector<int> elimination_tree(const std::vector<int>& offsets, const std::vector<int>& rows) {
  const int n = offsets.empty() ? 0 : static_cast<int>(offsets.size()) - 1;
  std::vector<int> parent(n, -1), ancestor(n, -1);
  // Path compression through `ancestor`: each entry walks up to its current root once.
  for (int k = 0; k < n; ++k)
    for (int p = offsets[k]; p < offsets[k + 1]; ++p)
      for (int i = rows[p]; i != -1 && i < k;) {
        const int next = ancestor[i];
        ancestor[i] = k;
        if (next == -1) parent[i] = k;
        i = next;
      }
  return parent;
}

}  // namespace tsplinemm::geometry
