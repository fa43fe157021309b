"""Scene files: TOML → validated, frozen :class:`Scene` (no DOLFINx import here)."""

from __future__ import annotations

import tomllib
from pathlib import Path

from .errors import SceneError
from .schema import Scene, scene_from_dict

__all__ = ["Scene", "SceneError", "load_scene", "scene_from_dict", "scene_from_text"]


def scene_from_text(text: str, *, source: str | None = None, base_dir: str = ".") -> Scene:
    """Parse and validate TOML text; a syntax error is reported with its line like any other."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        line = getattr(err, "lineno", None)  # Python >= 3.14; older ones only say it in the text
        if line is None:
            import re

            m = re.search(r"at line (\d+)", str(err))
            line = int(m.group(1)) if m else None
        raise SceneError("<toml>", f"not valid TOML: {err}", source=source, line=line) from None
    return scene_from_dict(raw, source=source, text=text, base_dir=base_dir)


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file (see ``docs/scenes.md``).

    Relative paths inside the scene (a gmsh ``geometry.file``) are taken from the file's folder.
    """
    path = Path(path)
    if not path.is_file():
        raise SceneError("<file>", f"no scene file at '{path}'", source=str(path))
    return scene_from_text(path.read_text(), source=str(path), base_dir=str(path.resolve().parent))
