#pragma once
// The elimination tree of a symmetric sparse matrix (Liu 1990; Davis, "Direct Methods for Sparse
// Linear Systems", cs_etree): parent[j] is the row of L's first nonzero below the diagonal in
// column j (-1 at a root). The sparse Cholesky factorisations' symbolic analyses share it.
#include <vector>

namespace tsplinemm::geometry {

/// The elimination tree of an n x n symmetric pattern given by, for each k, the rows i < k of
/// column k's entries above the diagonal (`offsets` n + 1 long into `rows`, entries >= k ignored).
std::vector<int> elimination_tree(const std::vector<int>& offsets, const std::vector<int>& rows);

}  // namespace tsplinemm::geometry
