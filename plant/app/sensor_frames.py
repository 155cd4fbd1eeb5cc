"""The compiled form of a cycle's two sensor frames: sensor model, packing and E2E in one call.

:class:`CompiledSensorFrames` gives the bytes of :meth:`plant.app.sensor_channels.SensorChannels.raw`
followed by :meth:`plant.app.frames_out.FrameBuilder.sensor_frames` (with the same alive
counters, starting at 0 after :meth:`reset`) through :func:`plant.kernels.frames.sensor_frames`;
the codec's saturation counts (:attr:`dbc.codec.RawFrameCodec.clamps`) are counted as the
codec counts them. The layout of the two messages is read from the CAN matrix and checked
to be the one the kernel packs (16-bit little-endian signals on byte boundaries after the
E2E CRC byte and the counter nibble).
"""

from __future__ import annotations

from dbc import MSG_ACCEL_AXLE, MSG_ACCEL_BODY, e2e
from dbc.codec import RawCodec
from dbc.frame import Frame
from plant.app.sensor_channels import SensorChannels
from plant.errors import ParameterError, PlantError

#: the signals of each sensor frame and what they carry: a channel of SENSOR_ORDER or the cycle counter
SENSOR_FRAME_SIGNALS = ((MSG_ACCEL_BODY, (("AccBodyFront", 2), ("AccBodyRear", 3), ("AccBodyCoM", 4))),
                        (MSG_ACCEL_AXLE, (("CycleCounter", "cycle"), ("AccAxleFront", 0), ("AccAxleRear", 1))))


class CompiledSensorFrames:
    """PLANT_AccelBody and PLANT_AccelAxle of a cycle from the compiled integrator's sample.

    Parameters
    ----------
    codec : RawCodec
        The plant's codec (its matrix gives the layout; its clamp counter is counted into).
    sensors : SensorChannels
    acc_out : numpy.ndarray
        :class:`plant.app.integration.CompiledIntegrator`'s array (the sample's accelerations).
    """

    def __init__(self, codec: RawCodec, sensors: SensorChannels, acc_out) -> None:
        import numpy as np

        from plant.kernels import frames, halfcar

        self._run = frames.sensor_frames
        self._sensors = sensors
        self._acc = acc_out
        if any(not -2**31 < lo <= hi < 2**31 for _b, _s, _lsb, lo, hi in sensors.channels):
            # the kernel turns a count saturated to these limits into an int64: keep them far inside
            raise ParameterError(f"sensor count limits must be within +-2**31, got {sensors.channels!r}")
        self._ch = np.array([[b, s, lsb, lo, hi] for b, s, lsb, lo, hi in sensors.channels], dtype=np.float64)
        lay = [halfcar.OUT_A1, halfcar.OUT_A2, halfcar.OUT_ABF, halfcar.OUT_ABR, halfcar.OUT_A3]
        self._clamp_names = []
        self._ids = []
        for name, signals in SENSOR_FRAME_SIGNALS:
            fc = codec[name]
            msg = codec.db.get_message_by_name(name)
            self._check_layout(msg)
            lay.append(e2e.DATA_IDS[name])
            self._ids.append(fc.frame_id)
            by_name = {s.name: s for s in msg.signals}
            for sig, source in signals:
                lim = fc.limits[fc.index(sig)]
                lay += [frames.SOURCE_CYCLE if source == "cycle" else source, by_name[sig].start // 8,
                        lim.raw_min, lim.raw_max]
                self._clamp_names.append((name, sig))
        self._lay = np.array(lay, dtype=np.int64)
        self._clamps = codec.clamps
        self._table = frames.crc8_table()
        self._ctr = np.zeros(2, dtype=np.int64)
        self._buf = np.zeros(16, dtype=np.uint8)
        self._xi_warm = np.zeros((1, 5))
        self._run(self._ch, acc_out, self._xi_warm, 0, 0, self._lay, self._ctr, self._table, self._buf)  # compile
        self.reset()

    @staticmethod
    def _check_layout(msg) -> None:
        spec = {s.name: s for s in msg.signals}
        ok = msg.length == 8 and spec["E2E_CRC"].start == 0 and spec["E2E_CRC"].length == 8 \
            and spec["E2E_Counter"].start == 8 and spec["E2E_Counter"].length == 4 \
            and len(spec) == 5 and all(s.byte_order == "little_endian" for s in msg.signals) \
            and all(s.length == 16 and s.start % 8 == 0 for n, s in spec.items() if not n.startswith("E2E_"))
        if not ok:
            raise ParameterError(f"{msg.name}: not the layout the compiled sensor frames pack "
                                 "(8 bytes: CRC, counter nibble, three 16-bit little-endian signals)")

    def reset(self) -> None:
        """Both alive counters back to 0 (as :meth:`FrameBuilder.reset`)."""
        self._ctr[:] = 0

    def frames(self, k: int, s, xi_array, xi_list, rel: int) -> list[Frame]:
        """The two frames of cycle ``k`` for the sample ``s`` (in the integrator's array) and the
        noise row ``rel`` of the loaded chunk (``xi_array`` and the same as lists, ``xi_list``)."""
        got = self._run(self._ch, self._acc, xi_array, rel, k, self._lay, self._ctr, self._table, self._buf)
        if got:
            if got < 0:
                self._sensors.raw(s, xi_list[rel])  # raises the pure path's error
                raise PlantError(f"cycle {k}: the compiled sensor frames saw a non-finite value the pure path did not")
            for bit, (msg, sig) in enumerate(self._clamp_names):
                if got >> bit & 1:
                    self._clamps.add(msg, sig)
        b = self._buf.tobytes()
        return [Frame(self._ids[0], b[:8]), Frame(self._ids[1], b[8:])]
