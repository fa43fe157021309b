"""The one error type a bad scene raises, naming the key and where it is."""

from __future__ import annotations

import re

__all__ = ["SceneError", "locate_key", "printable"]


class SceneError(ValueError):
    """A scene is wrong: names the dotted key, the file and line if known, and what was expected."""

    def __init__(self, key: str, message: str, *, source: str | None = None, line: int | None = None):
        self.key = key
        self.source = source
        self.line = line
        self.message = message
        where = ""
        if source is not None:
            where = f" ({source}" + (f", line {line}" if line is not None else "") + ")"
        super().__init__(f"scene key '{key}'{where}: {message}")

    def __reduce__(self):  # picklable: an error found on one rank is raised on every rank
        return _scene_error, (type(self), self.key, self.message, self.source, self.line)


def _scene_error(cls, key, message, source, line):
    return cls(key, message, source=source, line=line)


# a table header names keys (letters first), so a row of a multi-line array "[1, 2, 3]" is none
_HEADER = re.compile(r"^\s*\[\[?\s*([A-Za-z_\"][A-Za-z0-9_\-.\" ]*?)\s*\]\]?\s*(#.*)?$")


def locate_key(text: str | None, key: str) -> int | None:
    """Best-effort 1-based line of a dotted key in TOML text (tomllib keeps no positions).

    ``bc[1].region`` means the ``region`` key of the second ``[[bc]]`` table. The search
    walks to the key's table (header or inline table) and returns the line assigning the
    last part, or the table's own line when the key is missing.
    """
    if not text:
        return None
    tokens = re.findall(r"([^.\[\]]+)|\[(\d+)\]", key)
    names = [(n, int(i) if i else None) for n, i in tokens]
    # fold indices onto the preceding name: [("bc", 1), ("region", None)]
    path: list[tuple[str, int | None]] = []
    for n, i in names:
        if n:
            path.append((n, None))
        elif path:
            path[-1] = (path[-1][0], i)
    if not path:
        return None
    lines = text.splitlines()
    # find the deepest table header that is a prefix of the path
    best_line, best_depth = None, -1
    section_of_line: list[str] = []
    section = ""
    for ln in lines:
        m = _HEADER.match(ln)
        if m:
            section = m.group(1).strip()
        section_of_line.append(section)
    for depth in range(len(path), 0, -1):
        name = ".".join(p for p, _ in path[:depth])
        index = path[depth - 1][1]
        seen = -1
        for i, ln in enumerate(lines):
            m = _HEADER.match(ln)
            if m and m.group(1).strip() == name:
                seen += 1
                if index is None or seen == index:
                    best_line, best_depth = i, depth
                    break
        if best_line is not None:
            break
    # walk the remaining parts in order (inline tables: `right = { plane = { axis = ...`)
    rest = [p for p, _ in path[best_depth:]] if best_line is not None else [p for p, _ in path]
    line = best_line + 1 if best_line is not None else 0
    pos = 0
    found = best_line
    for part in rest:
        pat = re.compile(rf"(^|[{{,])\s*\"?{re.escape(part)}\"?\s*=")
        hit = None
        for i in range(line, len(lines)):
            if i > line and _HEADER.match(lines[i]):
                break
            if best_line is None and section_of_line[i] != "" and part == rest[0]:
                continue  # a top-level key lives above the first header
            m = pat.search(lines[i], pos if i == line else 0)
            if m:
                hit = (i, m.end())
                break
        if hit is None:
            return found + 1 if found is not None else None
        found, (line, pos) = hit[0], hit
    return found + 1 if found is not None else None


def printable(text) -> str:
    """``text`` with control characters (a terminal's escape sequences, newlines) written as
    escapes, so a scene's title cannot move the cursor or recolour the terminal it is printed to."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))
