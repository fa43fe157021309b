"""Nonlinear solution of a step (PETSc SNES) and the step-size control around it."""

from .snes import NewtonResult, StepSolver
from .stepping import StepControl, StepFailure

__all__ = ["NewtonResult", "StepControl", "StepFailure", "StepSolver"]
