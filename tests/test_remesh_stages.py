"""The regeneration as stages (pfemx.remesh.stages) and the cloud operations they are built on
(Cloud.take / Cloud.append), each on small arrays."""

from __future__ import annotations

import numpy as np
import pytest

from pfemx.remesh import Cloud


def small_cloud():
    """Five particles, two tets sharing the face 1-2-3, with a nodal and a cell field."""
    x = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=float)
    cells = np.array([[0, 1, 2, 3], [4, 3, 2, 1]])
    return Cloud(x, cells, {"u": 10.0 * x, "p": np.arange(5.0)}, {"b": np.array([[7.0], [8.0]])},
                 np.array([10, 11, 12, 13, 14]), np.array([False, True, False, False, False]))


# --- Cloud.take / Cloud.append ----------------------------------------------------------------

def test_take_by_mask_keeps_the_particles_and_the_cells_whole():
    c = small_cloud()
    t = c.take(np.array([True, True, True, True, False]))  # particle 4 goes, with the cell it is in
    np.testing.assert_array_equal(t.x, c.x[:4])
    np.testing.assert_array_equal(t.nodal["u"], c.nodal["u"][:4])
    np.testing.assert_array_equal(t.nodal["p"], [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(t.ids, [10, 11, 12, 13])
    np.testing.assert_array_equal(t.fixed, [False, True, False, False])
    np.testing.assert_array_equal(t.cells, [[0, 1, 2, 3]])
    np.testing.assert_array_equal(t.cell_data["b"], [[7.0]])
    assert c.n_particles == 5 and c.n_cells == 2  # the cloud itself is unchanged


def test_take_by_index_renumbers_in_the_given_order():
    c = small_cloud()
    idx = np.array([4, 3, 2, 1])
    t = c.take(idx)
    np.testing.assert_array_equal(c.renumbering(idx), [-1, 3, 2, 1, 0])
    np.testing.assert_array_equal(t.x, c.x[idx])
    np.testing.assert_array_equal(t.ids, [14, 13, 12, 11])
    np.testing.assert_array_equal(t.cells, [[0, 1, 2, 3]])  # the second cell, renumbered
    np.testing.assert_array_equal(t.cell_data["b"], [[8.0]])
    np.testing.assert_array_equal(t.x[t.cells], c.x[c.cells[1:]])


def test_append_gives_fresh_ids_and_keeps_the_cells():
    c = small_cloud()
    pts = np.array([[0.2, 0.2, 0.2], [0.5, 0.5, 0.5]])
    a = c.append(pts, {"u": 10.0 * pts, "p": np.array([5.0, 6.0])})
    np.testing.assert_array_equal(a.x, np.vstack([c.x, pts]))
    np.testing.assert_array_equal(a.ids, [10, 11, 12, 13, 14, 15, 16])
    np.testing.assert_array_equal(a.fixed, [False, True, False, False, False, False, False])
    np.testing.assert_array_equal(a.nodal["p"], [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    np.testing.assert_array_equal(a.cells, c.cells)
    np.testing.assert_array_equal(a.cell_data["b"], c.cell_data["b"])
    # the largest id may have gone: first_id keeps ids of removed particles from coming back
    t = c.take(np.arange(4))
    assert t.append(pts[:1], {"u": pts[:1], "p": np.zeros(1)}).ids[-1] == 14
    np.testing.assert_array_equal(t.append(pts, {"u": pts, "p": np.zeros(2)}, fixed=[True, False], first_id=20).ids,
                                  [10, 11, 12, 13, 20, 21])
    with pytest.raises(ValueError, match="nodal fields"):
        c.append(pts, {"u": pts})
    empty = c.append(np.empty((0, 3)), {"u": np.empty((0, 3)), "p": np.empty(0)})
    np.testing.assert_array_equal(empty.x, c.x)
    np.testing.assert_array_equal(empty.ids, c.ids)
