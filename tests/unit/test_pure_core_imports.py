"""The pure core (geometry, formation, planning, estimation) must not import adapter libraries."""

import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
PURE = ["geometry", "formation", "planning", "estimation"]
FORBIDDEN = {"pymavlink", "mavsdk", "zenoh", "cv2"}


def _imported_roots(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    roots: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    return roots


@pytest.mark.parametrize("package", PURE)
def test_pure_package_sources_import_no_adapter_library(package):
    files = sorted((ROOT / "swarmpilot" / package).rglob("*.py"))
    assert files, f"swarmpilot/{package} has no sources"
    offenders = {str(f.relative_to(ROOT)): sorted(_imported_roots(f) & FORBIDDEN) for f in files}
    assert {k: v for k, v in offenders.items() if v} == {}


@pytest.mark.parametrize("package", PURE)
def test_importing_a_pure_package_loads_no_adapter_library_transitively(package):
    code = (
        f"import sys, importlib, pkgutil, swarmpilot.{package} as p\n"
        "for m in pkgutil.walk_packages(p.__path__, p.__name__ + '.'):\n"
        "    importlib.import_module(m.name)\n"
        f"print(sorted(set(k.split('.')[0] for k in sys.modules) & set({sorted(FORBIDDEN)!r})))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
