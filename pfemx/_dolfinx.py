"""Import DOLFINx the same way on both install routes.

The PyPI wheel ``dolfinx-solver-real`` needs ``import dolfinx_solver`` before
``dolfinx``/``petsc4py`` (it orders MPI and PETSc); Debian's ``python3-dolfinx`` has no
such module. Every module that needs DOLFINx imports it from here.
"""

try:  # PyPI wheel route
    import dolfinx_solver  # noqa: F401
except ImportError:  # Debian python3-dolfinx route
    pass

import dolfinx
from dolfinx import fem, io, mesh
from dolfinx.fem import petsc
from mpi4py import MPI
from petsc4py import PETSc

__all__ = ["MPI", "PETSc", "dolfinx", "fem", "io", "mesh", "petsc"]
