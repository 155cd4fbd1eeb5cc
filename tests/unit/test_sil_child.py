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
