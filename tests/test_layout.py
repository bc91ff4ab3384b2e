"""The package layout's import rule: the arrows point one way (launch.py -> runs -> agent, results,
config), results read run folders and never run them, and nothing is registered at import."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "physdreamer"
#: what each sub-package may import of the others
ALLOWED = {
    "agent": {"agent"},
    "config": {"config"},
    "results": {"results", "config"},
    "runs": {"runs", "agent", "results", "config"},
}


def imported_subpackages(path: Path) -> set[str]:
    """The ``physdreamer.<sub>`` packages a module imports (anywhere in it)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        out |= {n.split(".")[1] for n in names if n.startswith("physdreamer.")}
    return out


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_each_package_imports_only_the_layers_below_it(package):
    for path in sorted((PACKAGE / package).rglob("*.py")):
        wrong = imported_subpackages(path) - ALLOWED[package]
        assert not wrong, f"{path.relative_to(PACKAGE)} imports physdreamer.{sorted(wrong)}"


def test_no_module_is_over_400_lines():
    lengths = {p.name: len(p.read_text().splitlines()) for p in PACKAGE.rglob("*.py")}
    assert max(lengths.values()) <= 400, {k: n for k, n in lengths.items() if n > 400}


def test_importing_the_package_registers_nothing():
    code = (
        "import physdreamer.runs.modes, physdreamer.config\n"
        "from hydra.core.config_store import ConfigStore\n"
        "from omegaconf import OmegaConf\n"
        "assert 'physdreamer_schema.yaml' not in ConfigStore.instance().repo\n"
        "assert not OmegaConf.has_resolver('resume_or')\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=PACKAGE.parent)
