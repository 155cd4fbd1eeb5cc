"""cdc-sil bus: a non-loopback --host is refused in one short line naming the CLI flag."""

from __future__ import annotations

import pytest

from tools.cli import main


@pytest.mark.parametrize("host", ["10.0.0.1", "0.0.0.0"])
def test_non_loopback_host_refusal_is_one_short_cli_line(host, capsys) -> None:
    assert main(["bus", "--host", host, "--port", "0"]) == 2
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert cap.out == "" and len(err) == 1, err
    assert "--allow-non-loopback" in err[0] and host in err[0]
    assert "Hub(" not in err[0] and len(err[0]) <= 120, err[0]
