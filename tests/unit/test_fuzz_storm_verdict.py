"""The CRC storm's failsafe verdict, from a log alone (tools/faults/fuzz_report.py).

The clock of the failsafe deadline starts at the storm's first injection, or at the last
sample the log shows as usable when an injector starved by a loaded machine let the inputs
recover in between. The logs here are written by hand: a plant's axle and body frames every
2 ms cycle, corrupted copies where a storm is, and the ECU's command with or without its
failsafe bit.
"""

from __future__ import annotations

import dbc
import pytest
from dbc.codec import RawCodec
from dbc.e2e import DATA_IDS, next_counter, protected
from ecu.config import EcuConfig
from tools.faults.fuzz_report import deadlines_s, read_timeline, storm_failsafe

CODEC = RawCodec()
AXLE, BODY, CMD = (CODEC[n] for n in (dbc.MSG_ACCEL_AXLE, dbc.MSG_ACCEL_BODY, dbc.MSG_DAMPER_CMD))
DL = deadlines_s(EcuConfig())


def _line(t_s: float, can_id: int, data: bytes) -> str:
    return f"({t_s:.6f}) cdc0 {can_id:03X}#{data.hex().upper()}"


def _command(failsafe: bool) -> bytes:
    values = [0] * len(CMD.signal_names)
    values[CMD.index("CmdStatus")] = int(failsafe)
    return CMD.encode_raw(values)


def _log(tmp_path, n_cycles: int, stormed, failsafe_from: int | None):
    """A log of ``n_cycles`` plant cycles; ``stormed(k)``: corrupted copies in cycle k;
    the ECU's commands carry the failsafe bit from cycle ``failsafe_from`` on."""
    lines, ctr = [], 0
    for k in range(n_cycles):
        t = k * 0.002
        ax = [0] * len(AXLE.signal_names)
        ax[AXLE.index("CycleCounter")] = k
        axle = protected(DATA_IDS[AXLE.name], AXLE.encode_raw(ax), ctr)
        body = protected(DATA_IDS[BODY.name], BODY.encode_raw([0] * len(BODY.signal_names)), ctr)
        ctr = next_counter(ctr)
        lines += [_line(t, BODY.frame_id, body), _line(t, AXLE.frame_id, axle)]
        if stormed(k):
            for flip in (0x5A, 0x6B):
                for fid, data in ((AXLE.frame_id, axle), (BODY.frame_id, body)):
                    lines.append(_line(t, fid, bytes([data[0] ^ flip]) + data[1:]))
        lines.append(_line(t, CMD.frame_id, _command(failsafe_from is not None and k >= failsafe_from)))
    path = tmp_path / "bus.log"
    path.write_text("\n".join(lines) + "\n")
    return read_timeline(path)


def _storm_verdict(tl, first: int, last: int) -> dict:
    t0, t1 = first * 0.002, (last + 1) * 0.002
    entered = next((t for t, cs, *_ in tl.commands if t >= t0 and cs & 1), None)
    return storm_failsafe(tl.valid_samples, t0, t1, entered, DL["failsafe_s"])


def test_clean_inputs_are_usable_every_cycle_after_the_window_fills(tmp_path) -> None:
    tl = _log(tmp_path, 60, lambda k: False, None)
    # INIT needs two OK statuses on each input: from then on, one usable sample per cycle
    assert len(tl.valid_samples) >= 57 and tl.valid_samples[-1] == pytest.approx(59 * 0.002)


def test_a_storm_delivered_in_full_starts_the_clock_at_its_first_injection(tmp_path) -> None:
    hold_cycles = round(DL["failsafe_s"] / 0.002) - 3
    tl = _log(tmp_path, 200, lambda k: 50 <= k < 150, 50 + hold_cycles + 1)
    v = _storm_verdict(tl, 50, 149)
    assert v["storm_delivered"] and v["failsafe_within_deadline"], v
    assert v["failsafe_clock_start_s"] == 0.0
    assert v["failsafe_latency_s"] == pytest.approx((hold_cycles + 1) * 0.002)


def test_a_late_failsafe_fails(tmp_path) -> None:
    tl = _log(tmp_path, 200, lambda k: 50 <= k < 150, 50 + 30)
    v = _storm_verdict(tl, 50, 149)
    assert v["storm_delivered"] and not v["failsafe_within_deadline"], v


def test_a_starved_injector_restarts_the_clock_at_the_last_usable_sample(tmp_path) -> None:
    # the injector misses cycles 56..69: eight clean frames empty the E2E window, the inputs
    # are usable again, and the ECU's hold rightly starts over when the storm comes back
    stormed = lambda k: 50 <= k < 150 and not 56 <= k < 70  # noqa: E731
    hold_cycles = round(DL["failsafe_s"] / 0.002) - 3
    tl = _log(tmp_path, 200, stormed, 70 + hold_cycles + 1)
    v = _storm_verdict(tl, 50, 149)
    assert v["failsafe_within_deadline"], v
    # the last usable sample: cycle 70's own axle frame, logged before its corrupted copies
    assert v["failsafe_clock_start_s"] == pytest.approx(20 * 0.002)
    # measured from the first injection the same entry would have been late
    assert (70 + hold_cycles + 1 - 50) * 0.002 > DL["failsafe_s"]


def test_an_ecu_that_never_fails_safe_under_a_delivered_storm_fails(tmp_path) -> None:
    tl = _log(tmp_path, 200, lambda k: 50 <= k < 150, None)
    v = _storm_verdict(tl, 50, 149)
    assert v["storm_delivered"] and not v["failsafe_within_deadline"], v
    assert v["longest_unusable_s"] > DL["failsafe_s"]


def test_a_storm_that_never_made_the_inputs_unusable_long_enough_is_not_delivered(tmp_path) -> None:
    # two stormed cycles in every twelve: the window empties in between, no long stretch
    tl = _log(tmp_path, 200, lambda k: 50 <= k < 150 and k % 12 < 2, None)
    v = _storm_verdict(tl, 50, 149)
    assert not v["storm_delivered"] and not v["failsafe_within_deadline"], v
