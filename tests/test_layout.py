"""Facts about the code's shape that a reviewer would otherwise check by hand: byte sources do
not know the simulators, modules stay small, and every package ships in the wheel."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[1]
MAX_MODULE_LINES = 500


def python_files(*folders: str) -> list[Path]:
    return sorted(p for folder in folders for p in (REPO / folder).rglob("*.py"))


def imported_modules(path: Path) -> set[str]:
    """Every module a file imports, at any depth of the file (also inside functions)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


def test_byte_sources_do_not_import_the_simulators() -> None:
    offenders = {
        str(path.relative_to(REPO)): sorted(m for m in imported_modules(path) if "bridge.sim" in m)
        for path in python_files("bridge/sources")
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_estimators_and_the_endpoint_do_not_reach_upstream() -> None:
    """The estimator never sees a socket or a byte source; the endpoint never parses serial
    bytes (it works on records)."""
    rules = {
        "bridge/fusion": ("bridge.mavlink", "bridge.sources", "bridge.protocol", "bridge.sim"),
        "bridge/mavlink": ("bridge.sources", "bridge.protocol", "bridge.sim", "bridge.fusion."),
        "bridge/calibration": ("bridge.mavlink", "bridge.sources", "bridge.sim"),
    }
    offenders = {}
    for folder, forbidden in rules.items():
        for path in python_files(folder):
            bad = sorted(m for m in imported_modules(path) if m.startswith(forbidden))
            if bad:
                offenders[str(path.relative_to(REPO))] = bad
    assert offenders == {}


def test_no_module_is_longer_than_500_lines() -> None:
    long = {
        str(path.relative_to(REPO)): n
        for path in python_files("bridge", "tui")
        if (n := len(path.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES
    }
    assert long == {}


def test_every_package_folder_ships_in_the_wheel() -> None:
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    listed = set(config["tool"]["setuptools"]["packages"])
    on_disk = {
        ".".join(init.parent.relative_to(REPO).parts)
        for folder in ("bridge", "tui")
        for init in (REPO / folder).rglob("__init__.py")
    }
    assert on_disk - listed == set(), "add these to [tool.setuptools] packages in pyproject.toml"
    mapped = config["tool"]["setuptools"]["package-dir"]
    assert mapped == {"bridge.firmware_src": "firmware"}
    assert listed - on_disk == {"bridge.firmware_src"}
