"""Every subpackage is shipped: a regular (non-editable) install, as in docker/, gets them all."""

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.unit
def test_every_subpackage_is_listed_in_pyproject():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "pfemx").rglob("__init__.py")}
    assert found - listed == set(), f"not shipped: {sorted(found - listed)}"
    assert "pfemx.forms" in listed and cfg["package-dir"]["pfemx.forms"] == "forms"


def _python(code: str, cwd: Path, *flags: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *flags, "-c", code], cwd=cwd, capture_output=True, text=True,
                          env=env, timeout=300, check=False)


def test_source_checkout_imports_every_subpackage():
    """``python -c`` from the checkout puts the source ``pfemx/`` first on the path (it shadows any
    installed copy): its ``pfemx.forms`` must resolve there too (the link pfemx/forms → ../forms)."""
    p = _python("import pfemx, pfemx.forms, pfemx.simulation; print(pfemx.__file__); print(pfemx.forms.__file__)", ROOT)
    assert p.returncode == 0, p.stderr
    # found through the source package's own path (an editable install's finder would give ../forms)
    assert [Path(line) for line in p.stdout.split()] == [ROOT / "pfemx" / "__init__.py",
                                                        ROOT / "pfemx" / "forms" / "__init__.py"]


def test_installed_package_imports_from_a_folder_holding_the_source(tmp_path):
    """A regular install (as in docker/), imported from the checkout with the working directory
    kept off the path (-P): the installed package is used and has every subpackage."""
    target = tmp_path / "site"
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                          "--target", str(target), str(ROOT)], capture_output=True, text=True, timeout=600,
                         check=False)
    assert pip.returncode == 0, pip.stderr
    env = dict(os.environ, PYTHONPATH=str(target))
    code = ("import pfemx, pfemx.forms, pfemx.simulation, pfemx.forms.mixed_up; "
            "print(pfemx.__file__); print(pfemx.forms.__file__)")
    p = _python(code, ROOT, "-P", env=env)
    assert p.returncode == 0, p.stderr
    pkg, forms = (Path(line).resolve() for line in p.stdout.split())
    assert pkg.is_relative_to(target.resolve()) and forms.is_relative_to(target.resolve())
