"""The dependency direction of the house, read from every import statement in the tree.

common/ knows no service and no simulation; simulation/ knows common/ only; a service imports
common/, simulation/ and its own package, never another service nor the launcher
(``services/cli.py``, ``services/demo.py``, ``services/system_eval.py``, ``services/system_live.py``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SERVICES = sorted(p.name for p in (ROOT / "services").iterdir() if (p / "__init__.py").exists())
LAUNCHER = {
    "services.cli",
    "services.demo",
    "services.system_eval",
    "services.system_live",
    "services.system_bench",
    "services.two_hosts",
    "services.behaviour_eval",
    "services.__main__",
}


def imported_modules(path: Path) -> set[str]:
    """Every module named by an import in ``path`` (absolute imports; the tree uses no relative ones)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def owner(module: str) -> str:
    """The part of the house a dotted module belongs to: common, simulation, services.<name>, launcher."""
    parts = module.split(".")
    if parts[0] != "services":
        return parts[0]
    if module in LAUNCHER or any(module.startswith(m + ".") for m in LAUNCHER):
        return "launcher"
    return f"services.{parts[1]}" if len(parts) > 1 else "services"


def violations(folder: str, allowed: set[str]) -> list[str]:
    bad = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        for module in imported_modules(path):
            if module.split(".")[0] not in ("common", "services", "simulation"):
                continue
            where = owner(module)
            if where not in allowed and where != "services":
                bad.append(f"{path.relative_to(ROOT)} imports {module}")
    return bad


def test_common_knows_no_service_and_no_simulation():
    assert violations("common", {"common"}) == []


def test_simulation_knows_common_only():
    assert violations("simulation", {"common", "simulation"}) == []


@pytest.mark.parametrize("service", SERVICES)
def test_a_service_imports_no_other_service_nor_the_launcher(service):
    assert violations(f"services/{service}", {"common", "simulation", f"services.{service}"}) == []


def test_every_process_has_a_folder():
    assert set(SERVICES) >= {"capture", "perception", "memory", "reasoner", "motion", "actuator"}
