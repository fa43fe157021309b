"""Physical effects a scene can declare; the driver builds only the declared ones."""

from .mechanics import Mechanics
from .surface_loads import SurfaceLoads

__all__ = ["Mechanics", "SurfaceLoads"]
