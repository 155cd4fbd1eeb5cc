"""The plant's start gate (``python -m plant --start-after FILE``): it waits for the file, and no longer."""

from __future__ import annotations

import threading

import pytest

from dbc.link.errors import OptionError
from dbc.link.start_gate import wait_for_start


def test_an_existing_file_lets_the_node_start_at_once(tmp_path) -> None:
    gate = tmp_path / "plant.start"
    gate.touch()
    assert wait_for_start(gate, timeout_s=5.0) < 5.0


def test_the_node_starts_when_the_supervisor_creates_the_file(tmp_path) -> None:
    gate = tmp_path / "plant.start"
    waited = []
    t = threading.Thread(target=lambda: waited.append(wait_for_start(gate, timeout_s=120.0)))
    t.start()
    assert not waited  # nothing lets it through before the file exists
    gate.touch()
    t.join(120.0)
    assert not t.is_alive() and len(waited) == 1


def test_a_file_that_never_comes_is_one_error_line(tmp_path) -> None:
    with pytest.raises(OptionError, match=r"--start-after .*plant.start: not created within 0.05 s"):
        wait_for_start(tmp_path / "plant.start", timeout_s=0.05)
