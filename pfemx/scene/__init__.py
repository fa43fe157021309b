"""Scene files: TOML → validated, frozen :class:`Scene` (no DOLFINx import here)."""

from __future__ import annotations

import tomllib
from pathlib import Path

from .errors import SceneError
from .schema import Scene, register_section, scene_from_dict

__all__ = ["Scene", "SceneError", "load_scene", "register_section", "scene_from_dict", "scene_from_text"]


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
    if path.is_dir():
        raise SceneError("<file>", f"'{path}' is a directory, not a scene file", source=str(path))
    if not path.is_file():
        raise SceneError("<file>", f"no scene file at '{path}'", source=str(path))
    try:
        data = path.read_bytes()
    except OSError as err:  # unreadable: permissions, a vanished file, an I/O error
        raise SceneError("<file>", f"cannot read '{path}': {err.strerror or err}", source=str(path)) from None
    # TOML is UTF-8 by definition (not the locale's encoding); a NUL byte means a binary file
    if b"\x00" in data:
        raise SceneError("<file>", f"'{path}' is a binary file, not a TOML text", source=str(path))
    try:
        text = data.decode("utf-8-sig")  # an editor's byte-order mark is not part of the text
    except UnicodeDecodeError as err:
        line = data[:err.start].count(b"\n") + 1
        raise SceneError("<file>", f"'{path}' is not UTF-8 text (byte 0x{data[err.start]:02x} at offset {err.start}); "
                         "a scene is a TOML file, which is UTF-8", source=str(path), line=line) from None
    return scene_from_text(text, source=str(path), base_dir=str(path.resolve().parent))
