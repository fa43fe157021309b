"""Every subpackage is shipped: a regular (non-editable) install, as in docker/, gets them all."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_listed_in_pyproject():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "pfemx").rglob("__init__.py")}
    assert found - listed == set(), f"not shipped: {sorted(found - listed)}"
    assert "pfemx.forms" in listed and cfg["package-dir"]["pfemx.forms"] == "forms"
