"""``cdc-sil test`` end to end: a passing fault scenario with a confirmed DTC and the failing example,
the verdict table, the JUnit XML's shape, the HTML page; the same verdicts on a Dask LocalCluster."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from fault_procs import ROOT, env, kill_mentioning
from junit_shape import check_shape

pytestmark = pytest.mark.slow

@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    """One ``cdc-sil test`` of a passing DTC scenario and the failing example, with both reports."""
    tmp = tmp_path_factory.mktemp("suite")
    out, junit, page = tmp / "out", tmp / "report.xml", tmp / "report.html"
    try:
        p = subprocess.run([sys.executable, "-P", "-m", "tools.cli", "test", "dtc_crc_confirmed",
                            "examples/failing_comfort", "--out", str(out), "--junit", str(junit), "--html", str(page),
                            "--jobs", "2"], cwd=str(ROOT), env=env(), capture_output=True, text=True, timeout=600)
    finally:
        kill_mentioning(str(tmp))
    return p, tmp, out, junit, page


def test_a_fault_scenario_with_a_confirmed_dtc_and_the_failing_example(suite):
    p, _, out, junit, page = suite
    assert p.returncode == 1, p.stdout + p.stderr  # the failing example fails
    text = p.stdout
    assert re.search(r"\[\d/2\] PASS  confirmed DTC after a CRC fault", text)
    assert re.search(r"\[\d/2\] FAIL  failing example", text)
    assert re.search(r"FAIL   comfort_gain_min_pct +[0-9.]+  >= 50 %", text)
    assert "pass   confirmed_dtcs.C40083" in text and "2 scenario(s)" in text

    root = ET.parse(junit).getroot()
    check_shape(root)
    suites = {s.get("name"): s for s in root}
    dtc = suites["confirmed DTC after a CRC fault"]
    assert dtc.get("failures") == "0"
    assert {tc.get("name") for tc in dtc} >= {"run_complete", "confirmed_dtcs.C40083", "confirmed_dtcs.500100",
                                              "failsafe_within_ms", "recovery_within_ms"}
    failing = [s for name, s in suites.items() if name.startswith("failing example")][0]
    failed = {tc.get("name"): tc.find("failure") for tc in failing if tc.find("failure") is not None}
    assert set(failed) == {"comfort_gain_min_pct", "deflection_max_m"}
    assert "expected >= 50 %" in failed["comfort_gain_min_pct"].get("message")
    for tc in root.iter("testcase"):
        m = re.fullmatch(r"\[\[ATTACHMENT\|(.+)\]\]", tc.find("system-out").text.splitlines()[0])
        assert m and Path(m.group(1)).is_dir() and (Path(m.group(1)) / "bus.log").is_file()

    run = next(out.glob("*-dtc_crc_confirmed"))
    summary = json.loads((run / "summary.json").read_text())
    assert summary["testbench"]["fault_episodes"][0]["start_s"] == 1.0 and summary["testbench"]["passed"]
    assert json.loads((run / "faults.json").read_text())[0]["carrier"] == "plant"

    html = page.read_text()
    assert html.count("data:image/png;base64,") >= 2 and run.resolve().as_uri() in html


def test_the_html_page_renders_in_headless_chromium(suite):
    _, tmp, _, _, page = suite
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("headless Chromium not installed (apt-get install -y chromium): the page's render is not checked")
    shot = tmp / "page.png"
    args = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--user-data-dir=" + str(tmp / "chromium")]
    subprocess.run(args + [f"--screenshot={shot}", "--window-size=1200,2000", page.resolve().as_uri()],
                   capture_output=True, timeout=120)
    dom = subprocess.run(args + ["--dump-dom", page.resolve().as_uri()], capture_output=True, text=True,
                         timeout=120).stdout
    assert shot.stat().st_size > 10_000
    assert "comfort_gain_min_pct" in dom and dom.count("<img") >= 2 and "FAIL" in dom


def test_the_same_verdicts_on_a_dask_local_cluster(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    from tools.testbench.suite import Case, run_suite

    scenario = tmp_path / "short.toml"
    scenario.write_text('name = "short"\nseed = 2026\nduration_s = 3.0\n[[road]]\nlevel = "C"\nlength_m = 50.0\n'
                        '[speed]\nv_kmh = 50.0\n[[fault]]\nkind = "freeze_counter"\nmessage = "PLANT_AccelBody"\n'
                        'at_s = 1.0\nduration_s = 0.5\n[expect]\nfault_counters_min = { CounterErrors = 10 }\n'
                        'failsafe_within_ms = 300\nrecovery_within_ms = 1000\ndeadline_misses_max = 0\n')
    try:
        (local,) = [r for _, r in run_suite([Case(0, str(scenario), str(tmp_path / "local"))], jobs=1)]
        with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                      dashboard_address=None) as cluster:
            (remote,) = [r for _, r in run_suite([Case(0, str(scenario), str(tmp_path / "dask"))],
                                                 scheduler=cluster.scheduler_address)]
    finally:
        kill_mentioning(str(tmp_path))
    assert local.passed and remote.passed, (local.verdicts, remote.verdicts)
    # a lockstep run with no injector is deterministic: the same log, the same verdicts
    assert (tmp_path / "local" / "bus.log").read_bytes() == (tmp_path / "dask" / "bus.log").read_bytes()
    assert [(v["check"], v["measured"], v["passed"]) for v in local.verdicts] == \
        [(v["check"], v["measured"], v["passed"]) for v in remote.verdicts]
