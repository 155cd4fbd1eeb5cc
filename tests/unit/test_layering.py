"""The three layers of DESIGN.md, enforced by scanning imports (as opendbc keeps car logic pure).

core and app modules of plant/ and ecu/ never touch the bus, sockets, processes, signals,
the clock or the environment; only ``node.py`` and ``__main__.py`` do. The ECU never imports
the plant (a real ECU has no plant model), the plant never imports the ECU, and the CAN
matrix package depends on neither.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
NODE_FILES = {"node.py", "__main__.py"}
#: modules that a pure (core or app) module must not import
IO_MODULES = {"can", "socket", "selectors", "subprocess", "threading", "multiprocessing",
              "signal", "time", "asyncio"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def _uses_environ(path: Path) -> bool:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return any(isinstance(n, ast.Attribute) and n.attr in {"environ", "getenv"} for n in ast.walk(tree))


def _modules(pkg: str) -> list[Path]:
    return sorted((ROOT / pkg).rglob("*.py"))


@pytest.mark.parametrize("pkg", ["plant", "ecu"])
def test_core_and_app_do_no_io(pkg: str) -> None:
    bad = []
    for path in _modules(pkg):
        if path.name in NODE_FILES:
            continue
        hits = _imports(path) & IO_MODULES
        if hits or _uses_environ(path):
            bad.append(f"{path.relative_to(ROOT)}: {sorted(hits) or 'os.environ'}")
    assert not bad, "pure modules doing I/O:\n" + "\n".join(bad)


def test_ecu_never_imports_plant() -> None:
    bad = [str(p.relative_to(ROOT)) for p in _modules("ecu") if "plant" in _imports(p)]
    assert not bad, f"ECU modules importing the plant: {bad}"


def test_plant_never_imports_ecu() -> None:
    bad = [str(p.relative_to(ROOT)) for p in _modules("plant") if "ecu" in _imports(p)]
    assert not bad, f"plant modules importing the ECU: {bad}"


def test_dbc_is_independent() -> None:
    # the node runtime (dbc/link/) is the one part of dbc/ that talks to the bus
    bad = [str(p.relative_to(ROOT)) for p in _modules("dbc")
           if _imports(p) & {"plant", "ecu", "tools"}
           or (not p.is_relative_to(ROOT / "dbc" / "link") and _imports(p) & {"can", "socket"})]
    assert not bad, f"dbc modules importing other layers or the bus: {bad}"


def test_the_scan_sees_the_packages() -> None:
    # guards against the scan passing vacuously (wrong root, empty package)
    for pkg in ("plant", "ecu", "dbc", "tools"):
        assert (ROOT / pkg / "__init__.py").is_file()
    assert {"argparse", "importlib"} <= _imports(ROOT / "tools" / "cli.py")
    assert len(_modules("plant")) > 1 and len(_modules("ecu")) > 1
