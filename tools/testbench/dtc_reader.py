"""The tester of a test run: reads the ECU's DTCs over UDS near the end of the run, through the hub.

A thread with its own connection to the run's hub opens udsoncan's client over can-isotp
(:func:`tools.diag.tester.open_client`) at once, follows the plant's simulated time on the
bus (PLANT_AccelAxle.CycleCounter, read by a listener on the client's notifier) and, at
``read_at_s``, asks ReadDTCInformation reportDTCByStatusMask. It reads before the plant's
last cycle because a lockstep ECU serves a tester inside its steps, and the run stops the
ECU right after the last one; a lockstep run does not wait for the tester, so the client is
ready before the read time (on a loaded machine, opening it at the read time and reading
every frame in the tester's own loop made the request reach the bus in the plant's last cycle). The verdict does not use what the
tester got: the request and the response are frames on the bus log, and
:mod:`tools.verdicts.dtc_checks` decodes them from there. ``response`` keeps the tester's
own view for the report only.
"""

from __future__ import annotations

import threading
from pathlib import Path

#: every status bit: the report lists each DTC with any bit set, the verdict reads confirmedDTC
DTC_STATUS_MASK = 0xFF
CYCLE_S = 0.002


class DtcReader:
    """The tester thread (a context manager); ``error`` says what went wrong, if anything."""

    def __init__(self, port: int, read_at_s: float, token_file: Path | None = None, timeout_s: float = 5.0) -> None:
        self.port = port
        self.read_at_s = read_at_s
        self.token_file = token_file
        self.timeout_s = timeout_s
        self.response: list[tuple[int, int]] | None = None
        self.error: str | None = None
        self._over = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> "DtcReader":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._over.set()
        self._thread.join(self.timeout_s + 5.0)

    def _bus(self):
        import can

        kw = {"token_file": str(self.token_file)} if self.token_file else {}
        return can.Bus(interface="cdcsil", channel="cdc0", host="127.0.0.1", port=self.port, **kw)

    def _run(self) -> None:
        from tools.diag.tester import open_client

        try:
            bus = self._bus()
        except Exception as exc:  # noqa: BLE001 - reported with the run
            self.error = f"tester: cannot join the hub: {exc}"
            return
        clock = SimTimeWatch(self.read_at_s)
        try:
            with open_client(bus, timeout_s=self.timeout_s, listeners=[clock]) as client:
                while not (clock.reached.wait(0.1) or self._over.is_set()):
                    pass
                if not clock.reached.is_set():
                    self.error = f"tester: the run ended before {self.read_at_s:g} s"
                    return
                dtcs = client.get_dtc_by_status_mask(DTC_STATUS_MASK).service_data.dtcs
                self.response = [(d.id, d.status.get_byte_as_int()) for d in dtcs]
        except Exception as exc:  # noqa: BLE001 - a tester that failed is reported, the log still judges
            self.error = f"tester: {type(exc).__name__}: {exc}"
        finally:
            bus.shutdown()


class SimTimeWatch:
    """A python-can listener that sets ``reached`` once the plant's simulated time is ``at_s``
    (PLANT_AccelAxle.CycleCounter, unwrapped; frames with a wrong length are not the plant's)."""

    def __init__(self, at_s: float) -> None:
        import dbc
        from dbc.codec import RawCodec

        self.reached = threading.Event()
        self._axle_id = dbc.FRAME_IDS[dbc.MSG_ACCEL_AXLE]
        self._axle = RawCodec()[dbc.MSG_ACCEL_AXLE]
        self._target = int(round(at_s / CYCLE_S))
        self.cycle = -1
        self._last: int | None = None

    def on_message_received(self, msg) -> None:
        if self.reached.is_set() or msg.arbitration_id != self._axle_id or len(msg.data) != self._axle.length:
            return
        counter = self._axle.decode_raw(bytes(msg.data)).CycleCounter
        if self._last is None:
            self.cycle = counter
        else:
            step = (counter - self._last) & 0xFFFF
            if 0 < step < 0x8000:
                self.cycle += step
        self._last = counter
        if self.cycle >= self._target:
            self.reached.set()

    # the rest of python-can's Listener interface
    def __call__(self, msg) -> None:
        self.on_message_received(msg)

    def on_error(self, exc: Exception) -> None:
        pass

    def stop(self) -> None:
        pass
