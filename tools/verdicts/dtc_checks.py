"""Confirmed DTCs, decoded from the UDS exchange on the bus log (not from the tester's own view).

At the end of a test run a tester asks the ECU ReadDTCInformation, reportDTCByStatusMask
(``19 02 MASK``, :mod:`tools.testbench.dtc_reader`); request and response travel as ISO-TP
(ISO 15765-2) frames on TESTER_DiagReqPhys and ECU_DiagResp, and the logger records them like
every other frame. :func:`iso_tp_messages` reassembles the ECU's responses from the logged
frames (single frame, or first frame and its consecutive frames in sequence);
:func:`confirmed_dtcs_in_log` takes the last positive response ``59 02``: its status
availability mask, then 4 bytes per DTC (3 bytes code, 1 byte ISO 14229-1 status), confirmed
when bit 3 (confirmedDTC) is set.
"""

from __future__ import annotations

import numpy as np

from tools.verdicts.verdict import RunClock, Verdict, verdict

CONFIRMED_DTC_BIT = 0x08
READ_DTC_SID, REPORT_BY_STATUS_MASK = 0x19, 0x02
POSITIVE_OFFSET = 0x40


def iso_tp_messages(log) -> list[tuple[float, bytes]]:
    """``(log time of the last frame, payload)`` of every complete ISO-TP message on ECU_DiagResp."""
    rows = log["ECU_DiagResp"]
    ok = rows.valid
    columns = np.stack([rows.raw(f"RespByte{i}")[ok] for i in range(8)], axis=1).astype(np.uint8)
    payloads = [bytes(row) for row in columns]
    times = rows.t_s[ok]
    out: list[tuple[float, bytes]] = []
    buf = bytearray()
    want, seq = 0, 0
    for t, data in zip(times.tolist(), payloads):
        pci = data[0] >> 4
        if pci == 0:  # single frame
            n = data[0] & 0x0F
            if 1 <= n <= 7:
                out.append((t, data[1:1 + n]))
            want = 0
        elif pci == 1:  # first frame
            want = ((data[0] & 0x0F) << 8) | data[1]
            buf = bytearray(data[2:8])
            seq = 1
        elif pci == 2 and want:  # consecutive frame
            if data[0] & 0x0F != seq & 0x0F:
                want = 0  # out of sequence: the message is lost
                continue
            buf += data[1:8]
            seq += 1
            if len(buf) >= want:
                out.append((t, bytes(buf[:want])))
                want = 0
    return out


def dtc_report(log) -> tuple[float, dict[int, int]] | None:
    """``(log time, {DTC: status})`` of the last ``59 02`` response in the log; None without one."""
    found = None
    for t, msg in iso_tp_messages(log):
        if len(msg) >= 3 and msg[0] == READ_DTC_SID + POSITIVE_OFFSET and msg[1] == REPORT_BY_STATUS_MASK:
            body = msg[3:]
            found = (t, {int.from_bytes(body[i:i + 3], "big"): body[i + 3] for i in range(0, len(body) - 3, 4)})
    return found


def confirmed_dtcs_in_log(log, clock: RunClock, expected: tuple[int, ...]) -> list[Verdict]:
    """One verdict per expected DTC: confirmed in the last DTC report on the bus log."""
    report = dtc_report(log)
    if report is None:
        return [verdict(f"confirmed_dtcs.{code:06X}", "no DTC report on the bus", "confirmed", False,
                        what="ReadDTCInformation response:") for code in expected]
    t, dtcs = report
    sim, x = float(clock.sim_s(t)), float(clock.x_m(t))
    out = []
    for code in expected:
        status = dtcs.get(code)
        measured = "absent" if status is None else f"status 0x{status:02X}"
        ok = status is not None and bool(status & CONFIRMED_DTC_BIT)
        out.append(verdict(f"confirmed_dtcs.{code:06X}", measured, "confirmed (status bit 3)", ok, t_s=sim, x_m=x,
                           what=f"DTC {code:06X} in the ECU's report"))
    return out
