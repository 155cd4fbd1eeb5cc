"""The output rule: no output through a symbolic link, nothing overwritten without --force,
worker processes bounded by the CPUs. Driven through the helper and through the commands."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from dbc.link.errors import OutputFileError
from dbc.link.outfile import open_output, output_dir, write_output_text
from dbc.link.stats import emit_stats
from tools import cli
from tools.outputs import check_jobs, prepare_output_folder, usable_cpus
from tools.errors import UsageError


@pytest.fixture
def victim(tmp_path: Path) -> Path:
    p = tmp_path / "victim.txt"
    p.write_text("keep me\n", encoding="utf-8")
    return p


def test_a_link_is_never_written_through(tmp_path: Path, victim: Path) -> None:
    link = tmp_path / "out.txt"
    link.symlink_to(victim)
    for replace in (True, False):
        with pytest.raises(OutputFileError, match="is a symbolic link"):
            open_output(link, "w", replace=replace)
    with pytest.raises(OutputFileError, match="is a symbolic link"):
        open_output(link, "ab")
    assert victim.read_text(encoding="utf-8") == "keep me\n"


def test_new_files_are_created_once_and_existing_ones_replaced_only_when_asked(tmp_path: Path) -> None:
    p = tmp_path / "a.txt"
    write_output_text(p, "one", replace=False)
    with pytest.raises(OutputFileError, match="exists: not overwritten"):
        write_output_text(p, "two", replace=False)
    write_output_text(p, "two")
    assert p.read_text(encoding="utf-8") == "two"


def test_a_fifo_is_not_an_output_file(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OutputFileError, match="not a regular file"):
        open_output(fifo, "w")  # refused at once: no reader to wait for


def test_an_output_folder_that_is_a_link_is_refused(tmp_path: Path) -> None:
    (tmp_path / "real").mkdir()
    (tmp_path / "logs").symlink_to(tmp_path / "real")
    with pytest.raises(OutputFileError, match="is a symbolic link"):
        output_dir(tmp_path / "logs")


def test_a_nodes_stats_replace_a_planted_link_not_its_target(tmp_path: Path, victim: Path) -> None:
    stats = tmp_path / "ecu.json"
    stats.symlink_to(victim)
    emit_stats({"steps": 1}, str(stats))
    assert not stats.is_symlink() and victim.read_text(encoding="utf-8") == "keep me\n"
    planted = tmp_path / f"ecu2.json.tmp{os.getpid()}"  # the temporary name, planted first
    planted.symlink_to(victim)
    with pytest.raises(OutputFileError):
        emit_stats({"steps": 1}, str(tmp_path / "ecu2.json"))
    assert victim.read_text(encoding="utf-8") == "keep me\n"


def test_a_non_empty_folder_needs_force(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert prepare_output_folder(out, False) == out and out.is_dir()  # created
    prepare_output_folder(out, False)  # empty: fine
    (out / "bus.log").write_text("", encoding="utf-8")
    with pytest.raises(UsageError, match="is not empty.*--force"):
        prepare_output_folder(out, False)
    prepare_output_folder(out, True)


def test_jobs_are_bounded_by_the_cpus_unless_forced() -> None:
    n = usable_cpus()
    assert check_jobs(n, False) == n
    with pytest.raises(UsageError, match=f"--jobs {n + 1} is more than the {n} CPUs"):
        check_jobs(n + 1, False)
    assert check_jobs(n + 1, True) == n + 1
    with pytest.raises(UsageError, match=">= 1"):
        check_jobs(0, True)


def test_the_commands_follow_the_rule(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("x", encoding="utf-8")
    assert cli.main(["run", "--out", str(out), "--duration-s", "1"]) == 2
    assert "is not empty" in capsys.readouterr().err
    log = tmp_path / "bus.log"
    log.write_text("(0.000000) cdc0 100#00\n", encoding="ascii")
    csv = tmp_path / "bus.csv"
    assert cli.main(["decode", str(log), "--out", str(csv), "-q"]) == 0
    assert cli.main(["decode", str(log), "--out", str(csv), "-q"]) == 2
    assert "exists" in capsys.readouterr().err
    assert cli.main(["decode", str(log), "--out", str(csv), "-q", "--force"]) == 0
    assert cli.main(["decode", str(log), "-q", "--force", "-j", str(usable_cpus() + 1)]) == 0
