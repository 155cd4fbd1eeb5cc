"""The whole scenario library as CI runs it: ``cdc-sil test --jobs 2 --junit`` on the default set
passes (exit 0), every scenario has its testcases in the JUnit report, none failed, and the
scenarios that can run in one process did (the others as processes)."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from fault_procs import ROOT, env, kill_mentioning
from junit_shape import check_shape
from tools.testbench.library import default_set
from tools.testbench.runner import process_reason
from tools.testbench.spec import load_test

pytestmark = pytest.mark.slow


def test_the_library_passes_with_a_junit_report(tmp_path):
    out, junit = tmp_path / "out", tmp_path / "library.xml"
    try:
        p = subprocess.run([sys.executable, "-P", "-m", "tools.cli", "test", "--out", str(out), "--junit", str(junit),
                            "--jobs", "2", "--quiet"], cwd=str(ROOT), env=env(), capture_output=True, text=True,
                           timeout=3000)
    finally:
        kill_mentioning(str(tmp_path))
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-4000:]
    specs = [load_test(f) for f in default_set()]
    root = ET.parse(junit).getroot()
    check_shape(root)
    assert int(root.get("failures")) == 0 and int(root.get("errors")) == 0
    classnames = {tc.get("classname") for tc in root.iter("testcase")}
    assert len(classnames) == len(specs), sorted(classnames)
    headers = [line for line in p.stdout.splitlines() if line.startswith("[")]
    assert len(headers) == len(specs) and all("] PASS  " in h for h in headers), headers
    in_process = sum(", in-process)" in h for h in headers)
    assert in_process == sum(process_reason(s) is None for s in specs) > 0
    assert f"test: {len(specs)} scenario(s)" in p.stdout and "all passed" in p.stdout
