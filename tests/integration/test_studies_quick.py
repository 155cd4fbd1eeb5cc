"""The studies' CI-sized versions through the CLI: outputs exist, the tables carry the paper's
columns and numbers, and a result recomputed serially in this process equals what the
parallel CLI run wrote (seeds from the case keys, not from the workers)."""

from __future__ import annotations

import csv
import json
from collections import Counter
from pathlib import Path

import pytest

from tools import cli
from tools.studies.paper_tables import TABLE5, TABLE6

# one xdist worker for the module: a parametrized test reaches the table fixtures through
# request.getfixturevalue, which tests/conftest.py cannot see when it groups tests by fixture
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("tests/integration/test_studies_quick.py")]

PAPER_COLUMNS = ("| case | body mass/inertia | tyre stiffness | sigma (m/s^2) | paper level | paper error "
                 "| level (mode) |")


def _study(name: str, out: Path, *extra: str) -> str:
    from tools.outputs import usable_cpus

    jobs = str(min(2, usable_cpus()))  # the output rule allows at most one job per usable CPU
    rc = cli.main(["study", name, "--quick", "--jobs", jobs, "--quiet", "--out", str(out), *extra])
    assert rc == 0
    return (out / ("accuracy.md" if name == "accuracy" else f"{name}.md")).read_text()


@pytest.fixture(scope="module")
def table5(tmp_path_factory):
    out = tmp_path_factory.mktemp("table5")
    return out, _study("table5", out)


@pytest.fixture(scope="module")
def table6(tmp_path_factory):
    out = tmp_path_factory.mktemp("table6")
    return out, _study("table6", out)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


LEVELS = "ABCDEFGH" + "?" * 8  # 15 (unknown) prints as "?"


def _mode(levels: str) -> str:
    """The most frequent level; a tie goes to C only if C is among the most frequent, else
    to the lowest level (the study's honest mode)."""
    counts = Counter(levels)
    top = max(counts.values())
    return "C" if counts["C"] == top else min((k for k, n in counts.items() if n == top), key=LEVELS.index)


@pytest.mark.parametrize("fixture,paper,n", [("table5", TABLE5, 5), ("table6", TABLE6, 6)])
def test_table_outputs_and_paper_columns(request, fixture, paper, n):
    out, md = request.getfixturevalue(fixture)
    for f in (f"table{n}.md", f"table{n}.csv", f"table{n}_runs.csv", f"table{n}.png", "summary.json"):
        assert (out / f).stat().st_size > 0, f
    assert PAPER_COLUMNS in md
    assert "scored (the paper: 100 m)" in md  # the road length used is stated
    rows = _rows(out / f"table{n}.csv")
    assert len(rows) == 30  # 12 "+-X" cases x 2 signs + 6 cases at 0 %
    assert sorted({int(r["case"]) for r in rows}) == list(range(1, 19))
    runs = _rows(out / f"table{n}_runs.csv")
    for r in rows:
        p = paper[int(r["case"]) - 1]
        assert (float(r["body_mass_pct"]), abs(float(r["tyre_pct"])), float(r["sigma_mps2"])) == \
            (p.body_mass_pct, p.tyre_pct, p.sigma_mps2)
        assert (r["paper_level"], float(r["paper_error"])) == (p.level, p.error)
        # the row summarises its runs: the per-seed levels, their mode (ties to C only if C
        # is among the most frequent) and the count of correct ones
        mine = sorted((w for w in runs if (w["body_mass_pct"], w["tyre_pct"], w["sigma_mps2"])
                       == (r["body_mass_pct"], r["tyre_pct"], r["sigma_mps2"])), key=lambda w: int(w["seed"]))
        levels = "".join(LEVELS[int(w["level"])] for w in mine)
        assert len(mine) == int(r["n_seeds"]) > 0 and r["levels"] == levels, (r, levels)
        assert r["mode_level"] == _mode(levels) and int(r["n_correct"]) == levels.count("C"), r
    # the score is the rows': a "+-X" case is correct only if both signs are
    by_case: dict[int, list[bool]] = {}
    for r in rows:
        by_case.setdefault(int(r["case"]), []).append(r["mode_level"] == "C")
    correct = sorted(c for c, ok in by_case.items() if all(ok))
    score = json.loads((out / "summary.json").read_text())["score"]
    assert score["cases_total"] == 18 and score["cases_correct"] == len(correct)
    assert score["failed_cases"] == sorted(set(by_case) - set(correct))
    assert score["variants_correct"] == sum(r["mode_level"] == "C" for r in rows)
    assert score["windows_correct"] == sum(int(r["n_correct"]) for r in rows)
    assert score["paper_cases_correct"] == sum(p.level == "C" for p in paper)  # the paper's own column
    assert f"**{len(correct)}/18**" in md


def test_table5_recomputed_serially_is_identical(table5):
    from tools.studies.robustness import Chunk, RobustnessSpec, run_chunk

    out, _md = table5
    spec = RobustnessSpec(**{k: (tuple(tuple(x) for x in v) if k == "window_m" else tuple(v) if isinstance(v, list)
                                 else v) for k, v in json.loads((out / "summary.json").read_text())["spec"].items()})
    mine = run_chunk(Chunk(spec, ((0.0, 0.0), (30.0, -40.0))))
    written = {(float(r["body_mass_pct"]), float(r["tyre_pct"]), float(r["sigma_mps2"]), int(r["seed"])): r
               for r in _rows(out / "table5_runs.csv")}
    assert len(mine) == 2 * spec.seeds * len(spec.sigmas_mps2)
    for m in mine:
        w = written[(m.body_mass_pct, m.tyre_pct, m.sigma_mps2, m.seed)]
        assert (int(w["level"]), float(w["error"]), float(w["log_gd"])) == (m.level, m.error, m.log_gd)


def test_accuracy_quick(tmp_path):
    md = _study("accuracy", tmp_path)
    for f in ("accuracy.md", "windows.csv", "transitions.csv", "summary.json", "log_gd_axle.png",
              "log_gd_body.png", "confusion_axle.png", "confusion_axle_nominal.csv", "delays.png"):
        assert (tmp_path / f).stat().st_size > 0, f
    assert "\n### Targets\n" in md and "| true \\ estimated |" in md
    assert "### The ECU's fused classifier beside the single sensors" in md
    assert "what-if" not in md.lower()
    for f in ("log_gd_fused.png", "confusion_fused.png", "confusion_fused_nominal.csv"):
        assert (tmp_path / f).stat().st_size > 0, f
    windows = _rows(tmp_path / "windows.csv")
    assert {w["sensor"] for w in windows} == {"axle", "body", "fused"}
    # the fused row is the ECU's rule: every scored output says what it used
    assert {w["used"] for w in windows if w["sensor"] == "fused"} <= {"both", "axle", "body"}
    assert any(w["used"] == "both" for w in windows if w["sensor"] == "fused")
    assert {int(w["level"]) for w in windows} == set(range(6))
    assert {float(w["speed_kmh"]) for w in windows} == {70.0, 120.0}
    summary = json.loads((tmp_path / "summary.json").read_text())
    acc = summary["sensors"]["axle"]["nominal"]["accuracy"]
    ok = sum(w["raw_level"] == w["level"] for w in windows
             if w["sensor"] == "axle" and float(w["body_mass_pct"]) == 0 and float(w["tyre_pct"]) == 0)
    n = sum(1 for w in windows if w["sensor"] == "axle" and float(w["body_mass_pct"]) == 0
            and float(w["tyre_pct"]) == 0)
    assert acc == pytest.approx(ok / n)
    tr = _rows(tmp_path / "transitions.csv")
    assert {(t["from_level"], t["to_level"]) for t in tr} == {("2", "4"), ("4", "2")}
    assert {t["sensor"] for t in tr} == {"axle", "fused"}


def test_bad_options_give_one_line_and_exit_2(capsys, tmp_path):
    assert cli.main(["study", "table5", "--seeds", "0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--seeds" in err[0]
    assert cli.main(["study", "accuracy", "--speeds-kmh", "10", "--out", str(tmp_path)]) == 2
    capsys.readouterr()
    assert cli.main(["study", "accuracy", "--seed", "1001", "--out", str(tmp_path)]) == 2   # a tuning seed
    assert "tuning seed" in capsys.readouterr().err
