"""The shape of the code (docs/architecture.md): small functions and modules, apps that stack, one public core API.

These read the source, not the behaviour: each fails on a file a change makes too big or an
import that goes the wrong way.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from radon.complexity import cc_visit

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("estimation", "synth", "patients", "sessions", "aclpress_web", "scripts", "tests")
MAX_COMPLEXITY = 15
MAX_LINES = 400


def _sources() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py") if "migrations" not in p.parts)


def _imports(path: Path) -> set[str]:
    """Every module ``path`` imports, relative imports resolved against its package."""
    tree = ast.parse(path.read_text())
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
            found.add(".".join([*base, node.module] if node.module else base))
    return found


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_it_keeps_every_function_at_complexity_15_or_below(path: Path) -> None:
    too_complex = [f"{b.name} ({b.complexity})" for b in cc_visit(path.read_text()) if b.complexity > MAX_COMPLEXITY]
    assert not too_complex


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_it_keeps_every_module_at_400_lines_or_below(path: Path) -> None:
    assert len(path.read_text().splitlines()) <= MAX_LINES


def test_it_finds_the_imports_it_checks() -> None:
    """The import checks below would pass vacuously if ``_imports`` found nothing."""
    assert "estimation" in _imports(ROOT / "sessions" / "tasks.py")
    assert "estimation.io.tables" in _imports(ROOT / "estimation" / "io" / "bundle.py")
    assert "patients.models" in _imports(ROOT / "sessions" / "models" / "records.py")


def test_it_keeps_patients_below_sessions() -> None:
    upward = {
        str(p.relative_to(ROOT)): sorted(m for m in _imports(p) if m.split(".")[0] == "sessions")
        for p in (ROOT / "patients").rglob("*.py")
    }
    assert {k: v for k, v in upward.items() if v} == {}


def test_the_apps_import_only_the_cores_public_api() -> None:
    private = {
        str(p.relative_to(ROOT)): sorted(m for m in _imports(p) if m.startswith("estimation."))
        for app in ("patients", "sessions", "aclpress_web")
        for p in (ROOT / app).rglob("*.py")
    }
    assert {k: v for k, v in private.items() if v} == {}
