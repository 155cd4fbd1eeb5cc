"""SIL children start through tools.sil.child: python-can's eager MF4 import is kept out of
them (unless the logger writes .mf4), and the tools that look for a child by module find it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from tools.sil.launcher import python_module, runs_module


def test_a_child_command_names_its_module_and_keeps_mf4_only_when_asked() -> None:
    cmd = python_module("plant", "--seed", "1")
    assert cmd[1:5] == ["-P", "-m", "tools.sil.child", "plant"] and "--with-mf4" not in cmd
    assert "--with-mf4" in python_module("tools.sil.logger", with_mf4=True)
    assert runs_module(" ".join(cmd), "plant") and not runs_module(" ".join(cmd), "ecu")
    assert runs_module(" ".join(python_module("tools.sil.logger", "--out", "x.mf4", with_mf4=True)), "tools.sil.logger")
    assert runs_module("/usr/bin/python -P -m ecu --mode lockstep", "ecu")
    assert not runs_module("/usr/bin/python -c pass ecu", "ecu")


def test_a_child_imports_python_can_without_asammdf_unless_asked(tmp_path) -> None:
    (tmp_path / "probe_mf4.py").write_text("import sys, can\nprint(sys.modules.get('asammdf') is not None)\n")
    root = Path(__file__).resolve().parents[2]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(root)]))

    def probe(*flag: str) -> str:
        r = subprocess.run([sys.executable, "-P", "-m", "tools.sil.child", *flag, "probe_mf4"],
                           capture_output=True, text=True, timeout=120, env=env)
        assert r.returncode == 0, r.stderr
        return r.stdout.strip()

    assert probe() == "False"
    assert probe("--with-mf4") == "True"  # asammdf is in the test extra


def test_an_unknown_module_is_an_error() -> None:
    r = subprocess.run([sys.executable, "-P", "-m", "tools.sil.child", "no_such_module_here"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "no_such_module_here" in r.stderr


def _parent_imports(tmp_path, *extra: str) -> set[str]:
    """The modules ``cdc-sil run`` (processes, 0.1 s) imports in its own process."""
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-X", "importtime", "-m", "tools.cli", "run", "--duration-s", "0.1",
                        "--no-passive", "--no-plots", "--quiet", "--out", str(out), *extra],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return {line.split("|")[-1].strip() for line in r.stderr.splitlines() if line.startswith("import time:")}


def test_the_run_parent_imports_neither_numba_nor_asammdf(tmp_path) -> None:
    """The parent supervises and judges: it steps no app (numba) and reads no MF4 (asammdf,
    pandas), which cost it 1.3 s of every start; an .mf4 log brings asammdf back."""
    mods = _parent_imports(tmp_path)
    assert "can" in mods and "ecu.app" in mods  # the probe sees the imports at all
    # (a refused import of asammdf still prints its line: its submodules and pandas do not)
    assert "numba" not in mods and "asammdf.mdf" not in mods and "pandas" not in mods
    mods = _parent_imports(tmp_path / "mf4", "--log", str(tmp_path / "mf4" / "bus.mf4"))
    assert "asammdf.mdf" in mods and "numba" not in mods
