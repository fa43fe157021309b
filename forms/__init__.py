"""UFL weak forms of pfemx (shipped as ``pfemx.forms``): one module per formulation.

Every residual is written on the mesh of the last converged configuration (updated
Lagrangian, seed §2.1): the unknown is the displacement increment ``du`` of the step and
the deformation of the step is ``f = I + grad(du)``. Quadrature degrees are explicit:
one point for P1 gradient terms, two for P1×P1 mass-like terms (the PPP term, eq. 17).

The residuals and stresses take ``plane``: None for a 3D body (tetrahedra), "strain" or
"axisymmetric" for a 2D one (triangles), whose gradients are lifted to 3×3 by
:func:`pfemx.forms.kinematics.grad3` — the same forms serve both.
"""

from . import displacement, kinematics, loads, mixed_up, mixed_uphi, ppp

__all__ = ["displacement", "kinematics", "loads", "mixed_up", "mixed_uphi", "ppp"]
