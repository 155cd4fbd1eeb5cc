"""Worst-case bus load: the stuffed frame length, the matrix's figure, the CLI's exit codes."""

from __future__ import annotations

import itertools

import pytest

import dbc
from dbc.busload import bus_load, format_table, worst_case_frame_bits
from dbc.errors import DbcError
from tools import cli

#: docs/can-matrix.md#bus-load: worst-case load at 500 kbit/s at most this
MAX_LOAD_PERCENT = 50.0


def _stuffed_bits_brute_force(n_bits: int) -> int:
    """Most stuff bits any bit pattern of length ``n_bits`` can need (exhaustive search)."""
    worst = 0
    for bits in itertools.product((0, 1), repeat=n_bits):
        stuffed, run, last = 0, 0, None
        for b in bits:
            if b == last:
                run += 1
            else:
                run, last = 1, b
            if run == 5:  # a stuff bit of the other polarity follows and starts a new run
                stuffed += 1
                run, last = 1, 1 - b
        worst = max(worst, stuffed)
    return worst


@pytest.mark.parametrize("n_bits", [4, 5, 8, 9, 12, 13, 16])
def test_stuff_bound_matches_brute_force(n_bits):
    # the formula's stuffing term floor((L - 1) / 4) for a stuffed region of L bits
    assert _stuffed_bits_brute_force(n_bits) == (n_bits - 1) // 4


@pytest.mark.parametrize("dlc, bits", [(0, 55), (1, 65), (2, 75), (4, 95), (8, 135)])
def test_worst_case_frame_bits(dlc, bits):
    assert worst_case_frame_bits(dlc) == bits == 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


@pytest.mark.parametrize("dlc", [-1, 9, 64])
def test_frame_bits_rejects_non_classic_lengths(dlc):
    with pytest.raises(DbcError):
        worst_case_frame_bits(dlc)


def test_matrix_load_at_500_kbit():
    db = dbc.load_database()
    load = bus_load(db, 500_000)
    # the default configuration: every application message but the SecOC variant of the command
    assert {r.name for r in load.messages} == set(dbc.FRAME_IDS) - {"ECU_DamperCmdSecured"}
    expected = sum(worst_case_frame_bits(m.length) * 1000 / m.cycle_time for m in db.messages
                   if m.name in dbc.FRAME_IDS and m.name != "ECU_DamperCmdSecured")
    assert load.bits_per_s == pytest.approx(expected)
    assert load.percent == pytest.approx(100 * expected / 500_000)
    assert sum(r.percent for r in load.messages) == pytest.approx(load.percent)
    # the three 2 ms frames dominate: 3 * 135 bits / 2 ms = 202.5 kbit/s
    assert load.bits_per_s == pytest.approx(3 * 67_500 + 95 * 50 + 5 * 135 * 10)
    assert load.percent <= MAX_LOAD_PERCENT
    assert bus_load(db, 250_000).percent == pytest.approx(2 * load.percent)
    table = format_table(load)
    assert "ECU_DamperCmd" in table and f"{load.percent:.2f} %" in table


def test_matrix_load_with_a_tester_stays_within_the_budget():
    db = dbc.load_database()
    base, with_tester = bus_load(db, 500_000), bus_load(db, 500_000, tester=True)
    assert {r.name for r in with_tester.messages} == (set(dbc.FRAME_IDS) - {"ECU_DamperCmdSecured"}) \
        | set(dbc.DIAG_IDS)
    # request and response: one 8-byte frame per 10 ms each; functional request one per 100 ms
    assert with_tester.bits_per_s - base.bits_per_s == pytest.approx(2 * 135 * 100 + 135 * 10)
    assert with_tester.percent <= MAX_LOAD_PERCENT


def test_the_secoc_variant_replaces_the_command_never_adds_to_it():
    from dbc.busload import bus_loads, replaced_by

    db = dbc.load_database()
    assert replaced_by(db) == {"ECU_DamperCmdSecured": "ECU_DamperCmd"}
    for tester in (False, True):
        loads = bus_loads(db, 500_000, tester=tester)
        secured = {r.name for r in loads["ECU_DamperCmdSecured"].messages}
        assert "ECU_DamperCmdSecured" in secured and "ECU_DamperCmd" not in secured
        assert ("ECU_DiagResp" in secured) is tester
        assert loads["ECU_DamperCmdSecured"].percent == pytest.approx(loads["default"].percent)  # both 8 bytes
        assert max(v.percent for v in loads.values()) <= MAX_LOAD_PERCENT
    with pytest.raises(DbcError, match="not a variant"):
        bus_load(db, 500_000, variant="ECU_Status")


def test_sporadic_messages_and_bad_bitrates_are_rejected(tmp_path):
    path = tmp_path / "sporadic.dbc"
    path.write_text('VERSION ""\nNS_ :\nBS_:\nBU_: ECU\nBO_ 256 Sporadic: 8 ECU\n'
                    ' SG_ A : 0|8@1+ (1,0) [0|255] "" ECU\n')
    with pytest.raises(DbcError, match="Sporadic: no GenMsgCycleTime"):
        bus_load(dbc.load_database(path), 500_000)
    with pytest.raises(DbcError, match="bitrate"):
        bus_load(dbc.load_database(), 0)


def test_cli_passes_at_500k_and_fails_over_the_limit(capsys):
    assert cli.main(["busload"]) == 0
    out = capsys.readouterr().out
    assert "OK: every configuration within the limit of 50 %" in out and "PLANT_AccelBody" in out
    assert "with a diagnostic tester attached:" in out and "ECU_DiagResp" in out
    assert "with ECU_DamperCmdSecured instead of ECU_DamperCmd: 42.80 %" in out
    assert "with ECU_DamperCmdSecured instead of ECU_DamperCmd: 48.47 %" in out  # and a tester
    assert cli.main(["busload", "--bitrate", "250000"]) == 1
    assert "FAIL" in capsys.readouterr().out
    assert cli.main(["busload", "--max-percent", "40"]) == 1
    assert cli.main(["busload", "--dbc", dbc.default_dbc_path(), "--bitrate", "1000000"]) == 0


def test_cli_bad_input_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.dbc"
    bad.write_text("nonsense\n")
    assert cli.main(["busload", "--dbc", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cdc-sil busload: error: cannot load CAN database") and "\n" not in err
    assert cli.main(["busload", "--bitrate", "-5"]) == 2
    assert cli.main(["busload", "--max-percent", "0"]) == 2
