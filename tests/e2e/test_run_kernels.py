"""``cdc-sil run --kernels``: the choice reaches both nodes in both modes, and the log does not move.

The kernels' own bit identity is tested kernel by kernel (tests/unit/test_plant_kernels.py,
tests/unit/test_controller_compiled.py, tests/b2b/test_classifier_compiled_b2b.py); here the
command line's part: the option and its environment default, what the run reports, and one
run of each path giving the same bus.log.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tools.errors import UsageError
from tools.sil.inprocess import run_in_process

pytest.importorskip("numba")  # the compiled path is the optional 'fast' extra (in the test extra)


def test_pure_and_compiled_runs_write_the_same_log_and_say_which_ran(tmp_path) -> None:
    logs = {}
    for kernels in ("pure", "compiled"):
        r = run_in_process(None, seed=4, out=tmp_path / kernels, duration_s=4.0, passive=False, plots=False,
                           kernels=kernels)
        assert r.exit_code == 0, r.report
        assert r.summary["kernels"] == {"plant": kernels, "ecu": kernels}
        assert f"kernels: plant {kernels}, ECU {kernels}" in r.report
        logs[kernels] = (r.out / "bus.log").read_bytes()
    assert len(logs["pure"]) > 100_000
    assert logs["pure"] == logs["compiled"]


def test_a_bad_kernels_environment_is_one_usage_error(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("CDC_SIL_KERNELS", "fastest")
    with pytest.raises(UsageError, match=r"\$CDC_SIL_KERNELS.*one of auto, pure, compiled, got 'fastest'"):
        run_in_process(None, out=tmp_path / "run", duration_s=0.1, passive=False, plots=False)
    assert not (tmp_path / "run" / "bus.log").exists()  # refused before anything was written


@pytest.mark.slow
def test_the_processes_run_passes_the_choice_to_both_children(tmp_path) -> None:
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-P", "-m", "tools", "run", "--out", str(out), "--duration-s", "1.0",
                        "--no-passive", "--no-plots", "--quiet", "--kernels", "pure"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:] + r.stdout[-2000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["kernels"] == {"plant": "pure", "ecu": "pure"}
    assert json.loads((out / "plant.json").read_text())["kernels"] == "pure"
