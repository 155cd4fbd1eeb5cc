"""The layers, enforced by scanning imports (as opendbc keeps car logic pure).

- ``dbc/``, ``plant/`` and ``ecu/`` never import ``tools/``.
- Core and app modules (every module of ``plant/``, ``ecu/`` and ``dbc/`` except the node
  runtime) never import python-can, sockets, processes, signals, clocks or the node runtime,
  and never read the environment.
- Only the node runtime touches python-can: the ``dbc/link/`` package and the two nodes'
  ``node.py`` and ``__main__.py``.
- The ECU never imports the plant (a real ECU has no plant model), the plant never imports
  the ECU, and the CAN matrix package depends on neither.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: the node runtime: this package and these files of plant/ and ecu/
RUNTIME_PACKAGE = ROOT / "dbc" / "link"
NODE_FILES = {"node.py", "__main__.py"}
#: what a core or app module must not import (the node runtime included)
IO_MODULES = {"can", "socket", "selectors", "select", "subprocess", "threading", "multiprocessing",
              "signal", "time", "asyncio", "dbc.link"}


def _imports(path: Path) -> set[str]:
    """Every module an absolute import names, with each of its parents (``a.b.c``: a, a.b, a.b.c)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            modules = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
        else:
            continue
        for mod in modules:
            parts = mod.split(".")
            names.update(".".join(parts[:i]) for i in range(1, len(parts) + 1))
    return names


def _uses_environ(path: Path) -> bool:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return any(isinstance(n, ast.Attribute) and n.attr in {"environ", "getenv"} for n in ast.walk(tree))


def _modules(pkg: str) -> list[Path]:
    return sorted((ROOT / pkg).rglob("*.py"))


def _is_runtime(path: Path) -> bool:
    return path.is_relative_to(RUNTIME_PACKAGE) or (
        path.parent.name in ("plant", "ecu") and path.parent.parent == ROOT and path.name in NODE_FILES)


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


@pytest.mark.parametrize("pkg", ["dbc", "plant", "ecu"])
def test_never_imports_tools(pkg: str) -> None:
    bad = [_rel(p) for p in _modules(pkg) if "tools" in _imports(p)]
    assert not bad, f"modules importing tools/: {bad}"


@pytest.mark.parametrize("pkg", ["dbc", "plant", "ecu"])
def test_core_and_app_do_no_io(pkg: str) -> None:
    bad = []
    for path in _modules(pkg):
        if _is_runtime(path):
            continue
        hits = _imports(path) & IO_MODULES
        if hits or _uses_environ(path):
            bad.append(f"{_rel(path)}: {sorted(hits) or 'os.environ'}")
    assert not bad, "core modules doing I/O:\n" + "\n".join(bad)


def test_only_the_node_runtime_touches_python_can() -> None:
    users = {_rel(p) for pkg in ("dbc", "plant", "ecu") for p in _modules(pkg) if "can" in _imports(p)}
    assert users, "the scan found no python-can user at all"
    assert all(_is_runtime(ROOT / u) for u in users), sorted(u for u in users if not _is_runtime(ROOT / u))
    # and the runtime is where the bus lives
    assert {"dbc/link/bus.py", "dbc/link/sender.py"} <= users


def test_ecu_never_imports_plant() -> None:
    bad = [_rel(p) for p in _modules("ecu") if "plant" in _imports(p)]
    assert not bad, f"ECU modules importing the plant: {bad}"


def test_plant_never_imports_ecu() -> None:
    bad = [_rel(p) for p in _modules("plant") if "ecu" in _imports(p)]
    assert not bad, f"plant modules importing the ECU: {bad}"


def test_dbc_depends_on_neither_node() -> None:
    bad = [_rel(p) for p in _modules("dbc") if _imports(p) & {"plant", "ecu"}]
    assert not bad, f"dbc modules importing plant/ or ecu/: {bad}"


def test_the_scan_sees_the_packages() -> None:
    # guards against the scan passing vacuously (wrong root, empty package, blind import parser)
    for pkg in ("plant", "ecu", "dbc", "tools"):
        assert (ROOT / pkg / "__init__.py").is_file()
    assert {"argparse", "importlib"} <= _imports(ROOT / "tools" / "cli.py")
    assert {"dbc.link", "dbc.link.node"} <= _imports(ROOT / "plant" / "node.py")
    assert _is_runtime(ROOT / "ecu" / "__main__.py") and not _is_runtime(ROOT / "ecu" / "app.py")
    assert len(_modules("plant")) > 1 and len(_modules("ecu")) > 1 and len(_modules("dbc/link")) > 1
