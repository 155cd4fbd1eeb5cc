"""suspension.dbc and its loader: the matrix (docs/can-matrix.md), strict load, third-party readers."""

from __future__ import annotations

import logging
import math
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import dbc
from dbc.codec import PhysicalCodec, signal_limits
from dbc.errors import DatabaseLoadError

# The contract colleagues code against (docs/can-matrix.md#messages, one section per message):
# message -> (id, dlc, cycle_ms, sender, {signal: (start, length, signed, scale, unit)})
E2E = {"E2E_CRC": (0, 8, False, 1, ""), "E2E_Counter": (8, 4, False, 1, "")}
MATRIX = {
    "ECU_DamperCmd": (0x100, 8, 2, "ECU", {
        **E2E, "CmdStatus": (12, 4, False, 1, ""), "CycleEcho": (16, 16, False, 1, ""),
        "I_Front_mA": (32, 12, False, 1, "mA"), "I_Rear_mA": (44, 12, False, 1, "mA")}),
    "ECU_DamperCmdSecured": (0x101, 8, 2, "ECU", {
        "CmdStatus": (0, 4, False, 1, ""), "I_Front_mA": (8, 12, False, 1, "mA"),
        "I_Rear_mA": (20, 12, False, 1, "mA"), "FreshnessValue": (32, 8, False, 1, ""),
        "SecOC_MAC": (40, 24, False, 1, "")}),
    "PLANT_AccelAxle": (0x110, 8, 2, "PLANT", {
        **E2E, "CycleCounter": (16, 16, False, 1, ""),
        "AccAxleFront": (32, 16, True, 2**-6, "m/s^2"), "AccAxleRear": (48, 16, True, 2**-6, "m/s^2")}),
    "PLANT_AccelBody": (0x111, 8, 2, "PLANT", {
        **E2E, "AccBodyFront": (16, 16, True, 2**-10, "m/s^2"),
        "AccBodyRear": (32, 16, True, 2**-10, "m/s^2"), "AccBodyCoM": (48, 16, True, 2**-10, "m/s^2")}),
    "PLANT_VehicleSpeed": (0x120, 4, 20, "PLANT", {**E2E, "VehicleSpeed": (16, 16, False, 2**-8, "m/s")}),
    "ECU_Status": (0x300, 8, 100, "ECU", {
        **E2E, "RoadLevel": (12, 4, False, 1, ""), "SensorUsed": (16, 2, False, 1, ""),
        "ClassifierError": (18, 14, False, 2**-6, "decade^2"),
        "LogGdEstimate": (32, 16, True, 2**-10, "log10(m^3)"), "Beta": (48, 8, False, 2**-7, ""),
        "FaultBits": (56, 8, False, 1, "")}),
    "ECU_FaultCounters": (0x301, 8, 100, "ECU", {
        **E2E, **{n: (16 + 8 * i, 8, False, 1, "") for i, n in enumerate(
            ["CrcErrors", "CounterErrors", "LengthErrors", "Timeouts", "UnknownIds", "OutOfRange"])}}),
    "ECU_SecurityCounters": (0x302, 8, 100, "ECU", {
        **E2E, **{n: (16 + 8 * i, 8, False, 1, "") for i, n in enumerate(
            ["OwnIdFrames", "SecondSender", "StaleCycles", "CycleJumps", "SpeedImplausible", "TimeBases"])}}),
    "PLANT_RxCounters": (0x311, 8, 100, "PLANT", {
        **E2E, **{n: (16 + 8 * i, 8, False, 1, "") for i, n in enumerate(
            ["CmdRejected", "OwnIdFrames", "SecondSender", "StaleCommands", "SecOcFailures",
             "SecOcReplays"])}}),
    "PLANT_Truth": (0x310, 8, 100, "PLANT", {
        **E2E, "TrueLevel": (12, 4, False, 1, ""), "TrueLogGd": (16, 16, True, 2**-10, "log10(m^3)"),
        "Distance": (32, 24, False, 2**-4, "m")}),
}
RECEIVERS = {"ECU_DamperCmd": ["PLANT"], "ECU_DamperCmdSecured": ["PLANT"], "PLANT_AccelAxle": ["ECU"], "PLANT_AccelBody": ["ECU"],
             "PLANT_VehicleSpeed": ["ECU"], "ECU_Status": ["PLANT", "LOGGER"],
             "ECU_FaultCounters": ["LOGGER"], "ECU_SecurityCounters": ["LOGGER"], "PLANT_Truth": ["LOGGER"],
             "PLANT_RxCounters": ["LOGGER"]}
# diagnostic messages (ISO-TP frames, no E2E): message -> (id, sender, receiver, cycle_ms = the
# least frame gap the load budget assumes, DiagRequest/DiagResponse attribute)
DIAG = {"TESTER_DiagReqFunc": (0x7DF, "TESTER", "ECU", 100, "DiagRequest"),
        "TESTER_DiagReqPhys": (0x7E0, "TESTER", "ECU", 10, "DiagRequest"),
        "ECU_DiagResp": (0x7E8, "ECU", "TESTER", 10, "DiagResponse")}
LEVELS = {0: "A", 1: "B", 2: "C", 3: "D", 4: "E", 5: "F", 6: "G", 7: "H", 15: "unknown"}


@pytest.fixture(scope="module")
def db():
    return dbc.load_database()


def test_loads_strict_from_package_data_and_is_cached(db):
    import cantools

    path = Path(dbc.default_dbc_path())
    assert path.name == "suspension.dbc" and path.is_file()
    assert dbc.load_database() is db
    assert dbc.load_database(path) is db
    # strict load straight through cantools, as a user would do it
    cantools.database.load_file(str(path), strict=True)


def test_matrix_matches_the_contract(db):
    assert {m.name for m in db.messages} == set(MATRIX) | set(DIAG)
    assert sorted(n.name for n in db.nodes) == ["ECU", "LOGGER", "PLANT", "TESTER"]
    assert db.dbc.attributes["Baudrate"].value == dbc.BITRATE_BPS == 500_000
    assert dbc.FRAME_IDS == {name: spec[0] for name, spec in MATRIX.items()}
    for name, (frame_id, dlc, cycle_ms, sender, sigs) in MATRIX.items():
        msg = db.get_message_by_name(name)
        assert (msg.frame_id, msg.length, msg.cycle_time, msg.senders) == (frame_id, dlc, cycle_ms, [sender])
        assert not msg.is_extended_frame and msg.frame_id <= 0x7FF
        assert msg.comment, name
        assert [s.name for s in msg.signals] == list(sigs)  # start-bit order, E2E first
        for s in msg.signals:
            start, length, signed, scale, unit = sigs[s.name]
            assert (s.start, s.length, s.is_signed, s.byte_order) == (start, length, signed, "little_endian"), s.name
            assert s.scale == scale and s.offset == 0 and (s.unit or "") == unit, s.name
            assert math.log2(s.scale).is_integer(), f"{s.name}: scale must be a power of two"
            assert s.minimum is not None and s.maximum is not None, s.name
            assert s.receivers == RECEIVERS[name], s.name
            assert s.comment, s.name


def test_acceleration_signals_span_their_symmetric_int16_range(db):
    # axle Q9.6 (+-512 m/s^2: class F roads exceed +-128 m/s^2 at the wheel), body Q5.10 (+-32);
    # the legal range is the sensors' symmetric one (the rails +-32767 included): the ECU's
    # plausibility range, so raw -32768, which no sensor sends, is out of range
    for name, sig, lsb in [("PLANT_AccelAxle", "AccAxleFront", 2**-6), ("PLANT_AccelAxle", "AccAxleRear", 2**-6),
                           ("PLANT_AccelBody", "AccBodyFront", 2**-10), ("PLANT_AccelBody", "AccBodyRear", 2**-10),
                           ("PLANT_AccelBody", "AccBodyCoM", 2**-10)]:
        s = db.get_message_by_name(name).get_signal_by_name(sig)
        assert (s.minimum, s.maximum) == (-32767 * lsb, 32767 * lsb), sig
        assert f"2^{round(math.log2(lsb))} m/s^2" in s.comment, sig


def test_diagnostic_messages(db):
    assert dbc.DIAG_IDS == {name: spec[0] for name, spec in DIAG.items()}
    assert min(dbc.DIAG_IDS.values()) > max(dbc.FRAME_IDS.values())  # lowest priority on the bus
    for name, (frame_id, sender, receiver, cycle_ms, attr) in DIAG.items():
        msg = db.get_message_by_name(name)
        assert (msg.frame_id, msg.length, msg.senders, msg.cycle_time) == (frame_id, 8, [sender], cycle_ms)
        assert msg.dbc.attributes[attr].value == 1 and msg.dbc.attributes["GenMsgSendType"].value == 2
        assert msg.comment and "ISO 15765-2" in msg.comment, name
        # an ISO-TP frame byte by byte (PCI first), no E2E
        assert [(sg.start, sg.length, sg.is_signed, sg.receivers) for sg in msg.signals] == [
            (8 * k, 8, False, [receiver]) for k in range(8)]
        assert all(sg.comment for sg in msg.signals)


def test_every_application_frame_but_the_secoc_command_is_e2e_protected(db):
    assert dbc.E2E_PROTECTED == frozenset(MATRIX) - {"ECU_DamperCmdSecured"}
    assert "E2E_CRC" not in [s.name for s in db.get_message_by_name("ECU_DamperCmdSecured").signals]
    for msg in (m for m in db.messages if m.name in dbc.E2E_PROTECTED):
        crc, counter = msg.get_signal_by_name("E2E_CRC"), msg.get_signal_by_name("E2E_Counter")
        assert (crc.start, crc.length, counter.start, counter.length) == (0, 8, 8, 4)
        assert (counter.minimum, counter.maximum) == (0, 14)  # 15 is invalid in profile 11


def test_value_tables(db):
    for name, sig in [("ECU_Status", "RoadLevel"), ("PLANT_Truth", "TrueLevel")]:
        s = db.get_message_by_name(name).get_signal_by_name(sig)
        assert {int(k): str(v) for k, v in s.choices.items()} == LEVELS
        assert (s.minimum, s.maximum) == (0, dbc.ROAD_LEVEL_UNKNOWN)
    used = db.get_message_by_name("ECU_Status").get_signal_by_name("SensorUsed")
    assert {int(k): str(v) for k, v in used.choices.items()} == {
        dbc.SENSOR_AXLE: "axle", dbc.SENSOR_BODY: "body", dbc.SENSOR_FUSED: "fused"}


def test_bit_lists_documented(db):
    cmd = db.get_message_by_name("ECU_DamperCmd").get_signal_by_name("CmdStatus").comment
    assert all(f"bit{i}" in cmd for i in range(4))
    faults = db.get_message_by_name("ECU_Status").get_signal_by_name("FaultBits").comment
    assert all(f"bit{i}" in faults for i in range(8))
    masks = [getattr(dbc, n) for n in dbc.__all__ if n.startswith("FAULT_")]
    assert sorted(masks) == [1 << i for i in range(8)]


def _limits_cases(msg):
    """Per signal: (physical input, expected decoded value, clamped?)."""
    for s in msg.signals:
        lim = signal_limits(s)
        yield s.name, lim.phys_min, lim.phys_min, False
        yield s.name, lim.phys_max, lim.phys_max, False
        yield s.name, lim.phys_min - 3 * s.scale, lim.phys_min, True
        yield s.name, lim.phys_max + 3 * s.scale, lim.phys_max, True
        yield s.name, -1e12, lim.phys_min, True
        yield s.name, 1e12, lim.phys_max, True


def test_every_signal_round_trips_at_its_limits_and_saturates_beyond(db):
    codec = PhysicalCodec(db)
    for msg in db.messages:
        mid = {s.name: signal_limits(s).phys_min for s in msg.signals}
        for sig, value, expected, clamped in _limits_cases(msg):
            before = codec.clamps.get(msg.name, sig)
            data = codec.encode(msg.name, {**mid, sig: value})
            assert len(data) == msg.length
            decoded = codec.decode(msg.frame_id, data)
            assert decoded.values[sig] == expected, (msg.name, sig, value)
            # the other signals are untouched by this one's saturation
            assert all(decoded.values[k] == v for k, v in mid.items() if k != sig)
            assert codec.clamps.get(msg.name, sig) - before == int(clamped), (msg.name, sig, value)


def test_cantools_dump_reads_it_without_a_warning():
    proc = subprocess.run([sys.executable, "-W", "error", "-m", "cantools", "dump", dbc.default_dbc_path()],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert "warning" not in proc.stdout.lower()
    for name in MATRIX:
        assert f"Name:           {name}" in proc.stdout


def test_canmatrix_reads_it_without_a_warning(caplog):
    import canmatrix.formats

    caplog.set_level(logging.DEBUG)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dbs = canmatrix.formats.loadp(dbc.default_dbc_path())
    noisy = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert not noisy, [r.getMessage() for r in noisy]
    matrix = dbs[""]
    assert {f.name: f.arbitration_id.id for f in matrix.frames} == dbc.FRAME_IDS | dbc.DIAG_IDS
    for f in matrix.frames:
        assert not f.arbitration_id.extended
        if f.name in DIAG:
            assert f.cycle_time == DIAG[f.name][3]
            continue
        assert f.cycle_time == MATRIX[f.name][2]
        assert {s.name for s in f.signals} == set(MATRIX[f.name][4])


def test_canconvert_cli_converts_it_without_a_warning(tmp_path):
    # canmatrix is in the test extra; its canconvert script, run as a module so it does not
    # matter where pip put the script
    out = tmp_path / "copy.dbc"
    # canmatrix 1.2 declares --symExportEncoding twice, which click >= 8.2 warns about when it
    # builds the parser: a warning about canmatrix's command line, not about our DBC
    cli_own = "ignore:The parameter --symExportEncoding is used more than once:UserWarning"
    proc = subprocess.run([sys.executable, "-W", cli_own, "-m", "canmatrix.cli.convert", dbc.default_dbc_path(),
                           str(out)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "warn" not in (proc.stdout + proc.stderr).lower(), proc.stdout + proc.stderr
    assert out.stat().st_size > 0


OVERLAP = """VERSION ""
NS_ :
BS_:
BU_: ECU
BO_ 256 Bad: 8 ECU
 SG_ A : 0|8@1+ (1,0) [0|255] "" ECU
 SG_ B : 4|8@1+ (1,0) [0|255] "" ECU
"""


@pytest.mark.parametrize("content", [
    pytest.param("this is not a dbc\nat all\n", id="garbage"),
    pytest.param("", id="empty"),
    pytest.param('VERSION ""\nNS_ :\nBS_:\nBU_: ECU\n', id="no-messages"),
    pytest.param(OVERLAP, id="overlapping-signals"),
])
def test_bad_file_gives_one_line_database_load_error(tmp_path, content):
    path = tmp_path / "bad.dbc"
    path.write_text(content)
    with pytest.raises(DatabaseLoadError) as info:
        dbc.load_database(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg
    assert isinstance(info.value, ValueError)  # the CLI turns it into one line, exit 2


def test_missing_file_gives_database_load_error(tmp_path):
    with pytest.raises(DatabaseLoadError, match="No such file"):
        dbc.load_database(tmp_path / "nope.dbc")
