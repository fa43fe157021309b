"""pfemx: a 3D Particle Finite Element Method solver for large-deformation solids on DOLFINx.

Units throughout: mm, s, N, MPa, K (density in N·s²/mm⁴).

Use from Python::

    import pfemx
    scene = pfemx.load_scene("demos/cook_membrane/cook.toml")
    scene = scene.replace(**{"material.nu": 0.3})
    result = pfemx.run(scene, out="results/cook")
    result.history["tip_uy"]
    table = pfemx.study(scene, vary={"geometry.divisions": [[8, 8, 1], [16, 16, 1]]}, out="results/study")
"""

__version__ = "0.1.0"

from .materials.hardening import register_hardening
from .scene import Scene, SceneError, load_scene, scene_from_dict, scene_from_text
from .study import study  # registers [study]; the function shadows the module name: `from pfemx.study import ...`


def run(scene, out=None, **kwargs):
    """Run a scene (see :func:`pfemx.simulation.run`); imports DOLFINx on first use."""
    from .simulation import run as _run

    return _run(scene, out, **kwargs)


def plot_history(*args, **kwargs):
    """Plot history columns to PNG (see :func:`pfemx.io.plot.plot_history`)."""
    from .io.plot import plot_history as _plot

    return _plot(*args, **kwargs)


__all__ = ["Scene", "SceneError", "__version__", "load_scene", "plot_history", "register_hardening", "run",
           "scene_from_dict", "scene_from_text", "study"]
