"""registration::past_scan_edge: which points lie past a scan's own edge (their closest point on
the scan's surface is on its boundary), the part of a fitted face the heat map greys."""
import numpy as np
import pytest


def test_points_beyond_the_edge_are_past_it_those_over_the_surface_not(tsm):
    # A 4 x 4 mm flat patch in z = 0 (two triangles per cell), edges at x, y = 0 and 4.
    g = np.arange(5.0)
    vertices = np.array([[x, y, 0.0] for y in g for x in g])
    faces = np.array([f for j in range(4) for i in range(4) for f in
                      ([5 * j + i, 5 * j + i + 1, 5 * j + i + 6], [5 * j + i, 5 * j + i + 6, 5 * j + i + 5])])
    points = np.array([
        [2.0, 2.0, 1.0],   # over the middle
        [3.9, 2.0, 3.0],   # high over the surface, just inside the edge: fit error, not past
        [4.0, 2.0, 0.5],   # over the edge itself: its closest point is on the edge
        [5.0, 2.0, 0.0],   # beside the edge, in the plane
        [6.0, 2.0, 3.0],   # beyond and above
        [5.0, 5.0, 0.0],   # beyond a corner
        [2.0, -1.0, -2.0],  # beyond the y = 0 edge, below
    ])
    past = tsm.past_scan_edge(points, vertices, faces)
    assert past.dtype == bool
    assert past.tolist() == [False, False, True, True, True, True, True]
    # Without boundary (a closed tetrahedron) nothing is past an edge.
    tet = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    closed = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    assert not tsm.past_scan_edge(np.array([[3.0, 3, 3], [-2, 0, 0]]), tet, closed).any()


def test_bad_input_is_a_clear_error(tsm):
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    with pytest.raises(ValueError):
        tsm.past_scan_edge(np.array([[0.0, 0, np.nan]]), vertices, np.array([[0, 1, 2]]))
    with pytest.raises(ValueError):
        tsm.past_scan_edge(np.zeros((1, 3)), vertices, np.array([[0, 1, 5]]))
