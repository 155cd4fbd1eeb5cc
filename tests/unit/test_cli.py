"""The command line: every subcommand explains itself, bad input gets one line and exit 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tools import cli


def test_bare_command_prints_help_and_fails(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


@pytest.mark.parametrize("name", sorted(cli.SUBCOMMANDS))
def test_every_subcommand_has_help(name: str) -> None:
    mods = cli._available()
    if name not in mods:
        pytest.fail(f"subcommand {name!r} is listed but its module does not exist")
    with pytest.raises(SystemExit) as exc:
        cli.main([name, "--help"])
    assert exc.value.code == 0


def test_console_script_module_runs() -> None:
    out = subprocess.run([sys.executable, "-m", "tools", "--help"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0
    assert "cdc-sil" in out.stdout


def test_run_help_states_the_exit_code_rule(capsys: pytest.CaptureFixture[str]) -> None:
    from tools.sil.report import EXIT_CHECK_FAILED, EXIT_INTERRUPTED, EXIT_OK, EXIT_PROCESS_FAILED

    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    text = capsys.readouterr().out
    rule = text[text.index("Exit codes"):]
    for code in (EXIT_INTERRUPTED, EXIT_PROCESS_FAILED, 2, EXIT_CHECK_FAILED, EXIT_OK):
        assert f"\n  {code:<4} " in rule, code


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from importlib import metadata

    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith(f"cdc-sil {metadata.version('cdc-sil')} (python-can ")
