"""PFEM domain regeneration (seed Box 1) as functions on numpy arrays (no DOLFINx here).

A :class:`~pfemx.remesh.cloud.Cloud` holds the particles (the mesh nodes) with their nodal
fields and the tetrahedra with their Gauss-point history; each step of Box 1 maps a cloud to
a new one and reports what it did, so every step unit-tests on synthetic clouds. A 2D body's
cloud (plane strain, axisymmetric) holds counter-clockwise triangles in z = 0 and runs the same
steps (:func:`triangulate` is its constrained Delaunay).
"""

from .alpha_shape import AlphaShape, alpha_shape
from .boundary import BoundaryRefinement, refine_surface
from .cloud import Cloud
from .delaunay import RemeshError, tetrahedralize, triangulate
from .pipeline import RemeshCriteria, RemeshReport, remesh, remesh_with_fallbacks

__all__ = ["AlphaShape", "BoundaryRefinement", "Cloud", "RemeshCriteria", "RemeshError", "RemeshReport", "alpha_shape",
           "refine_surface", "remesh", "remesh_with_fallbacks", "tetrahedralize", "triangulate"]
