"""The round-trip floor of ``cdc-sil bench sil``: it measures real round trips and leaves nothing running."""

from __future__ import annotations

from tools.benchmarks.floor import ELEMENT, parse_cost_us, relay_round_trip


def test_the_relay_round_trip_echoes_and_stops_its_processes() -> None:
    r = relay_round_trip(n=30, warmup=2)
    # a figure per round trip, ordered (the autouse leak guard checks both helpers are gone)
    assert 0 < r["p50_us"] <= r["p99_us"]
    assert r["mean_us"] > 0


def test_the_parse_cost_is_measured_on_a_real_element() -> None:
    from dbc.link import wire

    p = wire.FrameParser("cdc0")
    p.feed(ELEMENT)
    m = p.messages.popleft()  # the element the figure is measured on is a valid frame
    assert (m.arbitration_id, bytes(m.data)) == (0x110, bytes.fromhex("0011223344556677"))
    c = parse_cost_us(n=200)
    assert c["parse_us"] > 0 and c["format_us"] > 0 and c["message_us"] > 0
