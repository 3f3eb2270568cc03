"""The layers of the code (pyproject.toml's import-linter contract): no import points up.

``lint-imports`` checks every import of ``app`` and ``workers``, those inside functions too;
the test fails with its report, which names each import that breaks a layer and its line."""

from __future__ import annotations

import pkgutil
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import app
import workers

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = ROOT / "pyproject.toml"


def _lint_imports(*config: Path) -> subprocess.CompletedProcess:
    beside_python = Path(sys.executable).with_name("lint-imports")
    command = str(beside_python) if beside_python.exists() else shutil.which("lint-imports")
    assert command, "lint-imports is not installed: pip install -e '.[test]'"
    return subprocess.run([command, "--no-cache", "--no-logo", *map(str, config)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def _contract() -> dict:
    contracts = tomllib.loads(PYPROJECT.read_text())["tool"]["importlinter"]["contracts"]
    (layers,) = [c for c in contracts if c["type"] == "layers"]
    return layers


def _named(layers: list[str]) -> set[str]:
    return {name.strip() for layer in layers for name in layer.replace(":", "|").split("|")}


def test_no_import_points_up_a_layer():
    run = _lint_imports()
    assert run.returncode == 0, f"an import points up a layer:\n{run.stdout}{run.stderr}"
    assert "0 broken" in run.stdout, run.stdout


def test_every_module_of_app_has_its_layer():
    """A new module or package of app (or workers) must be given a place in the layers, or
    nothing would check what it imports and what imports it."""
    named = _named(_contract()["layers"])
    found = {f"app.{m.name}" for m in pkgutil.iter_modules(app.__path__)} | {workers.__name__}
    assert found - named == set(), f"not in pyproject.toml's layers: {sorted(found - named)}"


def test_the_check_sees_the_real_imports(tmp_path):
    """The same contract with the engine put on top of the trips is broken, by imports it
    names: lint-imports reads this code's imports, not an empty graph."""
    config = tmp_path / "upside_down.toml"
    config.write_text(
        '[tool.importlinter]\nroot_packages = ["app", "workers"]\n\n'
        '[[tool.importlinter.contracts]]\nname = "upside down"\ntype = "layers"\n'
        'layers = ["app.engine", "app.trips"]\n')
    run = _lint_imports(config)
    assert run.returncode != 0, run.stdout
    assert "app.trips is not allowed to import app.engine" in run.stdout, run.stdout
