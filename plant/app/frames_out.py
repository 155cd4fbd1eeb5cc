"""The plant's frames: encoded with the DBC's raw codec, protected with the E2E alive counter and CRC."""

from __future__ import annotations

from dbc import FRAME_IDS, MSG_ACCEL_AXLE, MSG_ACCEL_BODY, MSG_PLANT_COUNTERS, MSG_TRUTH, MSG_VEHICLE_SPEED, e2e
from dbc.codec import RawCodec
from dbc.frame import Frame
from dbc.signals import signal_spec


class FrameBuilder:
    """Encodes and protects the plant's frames; one alive counter per message.

    Physical values (speed, log10 Gd, distance) become raw integers with the DBC's scaling
    through the project's quantiser (:meth:`dbc.signals.SignalSpec.to_raw`: half away from
    zero, saturated to the signal's range); the sensor counts arrive as raw integers.

    Parameters
    ----------
    codec : RawCodec
    """

    def __init__(self, codec: RawCodec) -> None:
        db = codec.db
        self._speed_raw = signal_spec(MSG_VEHICLE_SPEED, "VehicleSpeed", db).to_raw
        self._log_gd_raw = signal_spec(MSG_TRUTH, "TrueLogGd", db).to_raw
        self._distance_raw = signal_spec(MSG_TRUTH, "Distance", db).to_raw
        self._speed = codec[MSG_VEHICLE_SPEED]
        self._truth = codec[MSG_TRUTH]
        self._rx_counters = codec[MSG_PLANT_COUNTERS]
        self._body = codec[MSG_ACCEL_BODY]
        self._axle = codec[MSG_ACCEL_AXLE]
        self._ids = dict(e2e.DATA_IDS)
        self.reset()

    def reset(self) -> None:
        """Every alive counter back to 0."""
        self._counter = {name: 0 for name in FRAME_IDS}

    def _frame(self, name: str, payload: bytes) -> Frame:
        c = self._counter[name]
        self._counter[name] = e2e.next_counter(c)
        return Frame(self._ids[name], e2e.protected(self._ids[name], payload, c))

    def cycle(self, k: int, raw: list[int], speed_mps: float | None,
              truth: tuple[int, float, float] | None, counters=None) -> list[Frame]:
        """The frames of cycle ``k``, in bus order (AccelAxle last: it closes the cycle's group).

        Parameters
        ----------
        k : int
            Cycle index (CycleCounter is its low 16 bits).
        raw : list of int
            Sensor raw counts in :data:`plant.app.sensor_channels.SENSOR_ORDER`.
        speed_mps : float or None
            Vehicle speed, for a PLANT_VehicleSpeed frame this cycle; None for none.
        truth : (level, log10 Gd, x_m) or None
            For a PLANT_Truth frame this cycle; None for none.
        counters : Counters, optional
            With ``truth``: the app's counters for a PLANT_RxCounters frame (saturated to 255).
        """
        frames = self.slow_frames(speed_mps, truth, counters)
        frames += self.sensor_frames(k, raw)
        return frames

    def slow_frames(self, speed_mps: float | None, truth: tuple[int, float, float] | None,
                    counters=None) -> list[Frame]:
        """The frames of a cycle before the sensor frames (:meth:`cycle`'s arguments): speed,
        truth and the receive counters on the cycles that have them, else none."""
        frames = []
        if speed_mps is not None:
            frames.append(self._frame(MSG_VEHICLE_SPEED, self._speed.encode(
                VehicleSpeed=self._speed_raw(speed_mps))))
        if truth is not None:
            level, log_gd, x_m = truth
            frames.append(self._frame(MSG_TRUTH, self._truth.encode(
                TrueLevel=level, TrueLogGd=self._log_gd_raw(log_gd), Distance=self._distance_raw(x_m))))
            if counters is not None:
                c = counters
                frames.append(self._frame(MSG_PLANT_COUNTERS, self._rx_counters.encode(
                    CmdRejected=min(255, c.out_of_range_commands), OwnIdFrames=min(255, c.own_id_frames),
                    SecondSender=min(255, c.second_sender_commands), StaleCommands=min(255, c.stale_commands),
                    SecOcFailures=min(255, c.secoc_mac_failures + c.secoc_unauthenticated),
                    SecOcReplays=min(255, c.secoc_not_fresh))))
        return frames

    def sensor_frames(self, k: int, raw: list[int]) -> list[Frame]:
        """PLANT_AccelBody and PLANT_AccelAxle of cycle ``k`` (:meth:`cycle`'s arguments), the
        cycle's last two frames (:class:`plant.app.sensor_frames.CompiledSensorFrames` is the
        compiled form, sensor model included)."""
        return [self._frame(MSG_ACCEL_BODY, self._body.encode(AccBodyFront=raw[2], AccBodyRear=raw[3],
                                                              AccBodyCoM=raw[4])),
                self._frame(MSG_ACCEL_AXLE, self._axle.encode(CycleCounter=k & 0xFFFF, AccAxleFront=raw[0],
                                                              AccAxleRear=raw[1]))]
