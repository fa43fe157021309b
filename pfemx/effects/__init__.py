"""Physical effects a scene can declare; the driver builds only the declared ones.

:data:`REGISTRY` lists them in build order (:mod:`pfemx.effects.base`): an effect may use, while
it is built, the effects before it (the heat equation takes the tools' frictional heat sources).
"""

from .base import REGISTRY, Effect, declared, register
from .contact import Walls
from .dynamics import Newmark
from .mechanics import Mechanics
from .plasticity import J2Plasticity, SmallStrainJ2
from .surface_loads import SurfaceLoads
from .thermal import Thermal
from .tools import Tools

for _cls in (Mechanics, J2Plasticity, SmallStrainJ2, SurfaceLoads, Newmark, Walls, Tools, Thermal):
    register(_cls)

__all__ = ["REGISTRY", "Effect", "J2Plasticity", "Mechanics", "Newmark", "SmallStrainJ2", "SurfaceLoads", "Thermal",
           "Tools", "Walls", "declared", "register"]
