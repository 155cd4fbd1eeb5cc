"""The hub attacks of ``tools.faults.attacks.hub`` (what ``cdc-sil fuzz --attacks`` reports):
each plays its attack against real processes on 127.0.0.1, stops them all, and the defence
holds. The runs under attack are short (2 s simulated) and marked slow."""

from __future__ import annotations

import pytest

from fault_procs import kill_mentioning, wait_none_left
from tools.faults.attacks import ATTACKS
from tools.faults.attacks import hub as attacks


@pytest.fixture
def out(tmp_path):
    yield tmp_path
    kill_mentioning(str(tmp_path))


def test_the_hub_attacks_are_in_the_registry() -> None:
    assert all(a in ATTACKS for a in attacks.HUB_ATTACKS)
    assert [a.__name__ for a in attacks.HUB_ATTACKS] == ["silent_sockets", "idle_clients", "echo_never_read",
                                                          "garbage_stream", "flood"]


def test_silent_sockets_cannot_lock_new_clients_out(out) -> None:
    r = attacks.silent_sockets(out, n_silent=62, handshake_timeout_s=1.0)
    assert r["ok"] and r["held_after_deadline"] == 0
    assert r["pushed_out"] + r["timed_out"] == 62 and r["pushed_out"] > 0
    assert wait_none_left(str(out)) == []


def test_idle_clients_refuse_outsiders_and_let_the_token_in(out) -> None:
    r = attacks.idle_clients(out)
    assert r["ok"] and r["refused_without_token"] and r["reserved_slots_used"] == 2
    assert wait_none_left(str(out)) == []


def test_echo_never_read_is_dropped_without_growing_the_hub(out) -> None:
    r = attacks.echo_never_read(out, max_s=20.0)
    assert r["ok"] and r["dropped"] and r["hub_rss_growth_mb"] < 16
    assert r["drop_reasons"] == {"garbage": 1} and r["bad_by_kind"] == {"command_rate": 10}
    assert wait_none_left(str(out)) == []


@pytest.mark.slow
def test_garbage_streams_lose_no_frame_and_miss_no_deadline(out) -> None:
    r = attacks.garbage_stream(out, duration_s=2.0, baseline=False)
    assert r["ok"], r
    assert r["stream_connections"] == 1 and r["stream_dropped_by_hub"] == 1
    assert r["storm_connections"] > 1 and r["storm_dropped_by_hub"] >= r["storm_connections"]
    assert wait_none_left(str(out)) == []


@pytest.mark.slow
def test_a_flood_loses_no_honest_frame(out) -> None:
    r = attacks.flood(out, duration_s=2.0)
    assert r["ok"], r
    assert r["honest_frames_lost"] == 0 and r["cycles_without_command"] == 0 and r["deadline_misses"] == 0
    assert r["flood_frames_on_bus"] > 0 and (r["hub_throttles"] > 0 or r["flooder_dropped"])
    assert wait_none_left(str(out)) == []
