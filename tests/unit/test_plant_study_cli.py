"""`cdc-sil study table3/table4` front-ends: files written, tables printed, bad input rejected."""

from __future__ import annotations

import csv

from tools.cli import main


def test_table4_cli_writes_csv_png_and_prints_markdown(tmp_path, capsys):
    rc = main(["study", "table4", "--out", str(tmp_path), "--seeds", "2", "--length-m", "15"])
    assert rc == 0
    out = capsys.readouterr()
    assert "| mean |" in out.out and "paper" in out.out and "table4:" in out.err
    rows = list(csv.DictReader((tmp_path / "table4.csv").open()))
    assert [r["seed"] for r in rows] == ["1", "2"]
    assert float(rows[0]["rms_y3_hybrid_mps2"]) > 0
    assert (tmp_path / "table4.png").stat().st_size > 1000


def test_table3_cli(tmp_path, capsys):
    rc = main(["study", "table3", "--out", str(tmp_path), "--seeds", "1", "--length-m", "8",
               "--vehicle", "wide_current"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "| F |" in out and "[0, 2] A" in out
    rows = list(csv.DictReader((tmp_path / "table3.csv").open()))
    assert len(rows) == 30 and rows[0]["paper_cm"] == "1.5"
    assert len(list(csv.DictReader((tmp_path / "figure8.csv").open()))) == 30
    assert (tmp_path / "figure8.png").stat().st_size > 1000


def test_bad_input_is_one_line_error(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["study", "table4", "--out", str(out), "--seeds", "0"]) == 2
    assert "--seeds" in capsys.readouterr().err
    bad = tmp_path / "v.toml"
    bad.write_text("m4_kg = 1\n")
    assert main(["study", "table4", "--out", str(out), "--vehicle", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "m4_kg" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert main(["study", "table4", "--out", str(out), "--level", "Z"]) == 2


def test_a_study_keeps_the_output_rule(tmp_path, capsys):
    """A study refuses a non-empty --out folder and more jobs than CPUs unless --force."""
    from tools.outputs import usable_cpus

    args = ["study", "table4", "--out", str(tmp_path), "--seeds", "1", "--length-m", "8"]
    assert main(args) == 0
    first = (tmp_path / "table4.csv").read_bytes()
    capsys.readouterr()
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "is not empty" in err and "--force" in err and len(err.strip().splitlines()) == 1
    assert (tmp_path / "table4.csv").read_bytes() == first
    assert main([*args, "--force"]) == 0
    capsys.readouterr()
    fresh = str(tmp_path / "jobs")
    assert main(["study", "table5", "--out", fresh, "--jobs", str(usable_cpus() + 1)]) == 2
    assert "--jobs" in capsys.readouterr().err
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    (tmp_path / "elsewhere").mkdir()
    assert main(["study", "table4", "--out", str(link), "--seeds", "1", "--length-m", "8"]) == 2
    assert not any((tmp_path / "elsewhere").iterdir())


def test_band_verdict_accounts_for_the_sampling_error_of_a_5_seed_mean() -> None:
    import numpy as np

    from tools.studies.table3 import band_verdict

    band = (5.4, 6.7)
    per_seed = np.array([[6.0, 6.2, 6.4, 6.6, 6.8], [5.5, 5.6, 5.7, 5.8, 5.9]])
    assert band_verdict(per_seed.mean(axis=1), per_seed, band) == "yes"
    # 6.9 is 0.2 cm out; the 5-seed standard error of a 1-cm spread is ~0.35 cm
    noisy = np.array([[6.4, 6.4, 6.9, 7.4, 7.4]])
    assert band_verdict(noisy.mean(axis=1), noisy, band).startswith("within sampling error")
    # a tight spread far outside is a plain miss
    tight = np.array([[8.0, 8.01, 8.02, 8.03, 8.04]])
    assert band_verdict(tight.mean(axis=1), tight, band).startswith("no (")
