"""Who sent this, and can it be true? The ECU's guards on its inputs beyond E2E (pure).

E2E (:mod:`dbc.e2e`) tells an intact, in-sequence frame from a corrupt or lost one; it cannot
tell two senders apart. Every receiver here assumes another process may send any frame with
a correct CRC and the next alive counter. Two guards per input, applied where the frame
enters the app (:class:`ecu.app.EcuApp`), each a small state object with ``reset``:

- :class:`SenderGuard`: evidence of a second sender on one message ID. A sender never uses
  one alive counter twice with different data, and its counter never goes back: so a frame
  with a correct CRC that repeats the last counter with a different payload (the honest
  frame arriving after a forged "next" one, or the other way round), or whose counter is
  1..``max_delta_counter`` steps *behind* the last one (a replay), is evidence. After
  evidence the message's data are not used for ``distrust_ns``: which of the two is the
  plant cannot be known, so neither is used (the control law holds, then goes to failsafe).
- :class:`SpeedGuard`: the vehicle speed cannot change faster than a tyre can accelerate
  the car (``EcuConfig.speed_rate_max_mps2``); a larger step between two speed frames is
  refused and the last plausible speed stays the reference. After the speed deadline
  without a plausible frame any speed is taken again (a stopped and restarted sender).

The cycle counter's rule (stale, repeated, jumping cycles) is :mod:`ecu.cycle_rule`.
"""

from __future__ import annotations

#: modulus of the E2E profile 11 alive counter (0..14)
_COUNTER_MOD = 15


class SenderGuard:
    """Second-sender evidence on one message ID (see the module doc).

    Parameters
    ----------
    max_delta_counter : int
        The E2E receiver's tolerated forward step; a step back by as much is a replay.
    distrust_ns : int
        How long after the last evidence the message's data are not used [ns].

    Attributes
    ----------
    evidence : int
        Frames that showed a second sender.
    """

    def __init__(self, max_delta_counter: int, distrust_ns: int) -> None:
        self.max_back = int(max_delta_counter)
        self.distrust_ns = int(distrust_ns)
        self.evidence = 0
        self.reset()

    def reset(self) -> None:
        """Forget the last frame and any distrust (the counts are kept)."""
        self._counter: int | None = None
        self._data: bytes | None = None
        self._until_ns: int | None = None

    def observe(self, t_ns: int, counter: int, data: bytes, timed_out: bool) -> bool:
        """Take one frame with a correct CRC at ``t_ns``; True if it is evidence of a second sender.

        ``timed_out``: the message's receiver had timed out before this frame (a gap of a
        whole counter period or more: a step back is then no evidence).
        """
        last, last_data = self._counter, self._data
        self._counter, self._data = counter, data
        if last is None:
            return False
        back = (last - counter) % _COUNTER_MOD
        if (back == 0 and data != last_data) or (0 < back <= self.max_back and not timed_out):
            self.evidence += 1
            self._until_ns = t_ns + self.distrust_ns
            return True
        return False

    def trusted(self, t_ns: int) -> bool:
        """False within ``distrust_ns`` of the last evidence."""
        return self._until_ns is None or t_ns >= self._until_ns


class SpeedGuard:
    """Rate-of-change limit on the vehicle speed, from a physical bound (see the module doc).

    Parameters
    ----------
    lsb_mps : float
        The speed signal's LSB [m/s] (the DBC's factor).
    rate_max_mps2 : float
        Largest plausible change of speed per second [m/s^2].
    timeout_ns : int
        Without a plausible frame for this long [ns], the next one is taken as it is.

    Attributes
    ----------
    refused : int
        Speed frames refused as implausible.
    """

    #: the two readings' rounding to the LSB (half an LSB each) and one LSB of noise
    SLACK_LSB = 2

    def __init__(self, lsb_mps: float, rate_max_mps2: float, timeout_ns: int) -> None:
        self._raw_per_ns = rate_max_mps2 / lsb_mps * 1e-9
        self.timeout_ns = int(timeout_ns)
        self.refused = 0
        self.reset()

    def reset(self) -> None:
        """No reference speed (the count is kept)."""
        self._raw: int | None = None
        self._t_ns = 0

    def plausible(self, t_ns: int, raw: int) -> bool:
        """True if the speed ``raw`` (UQ8.8 counts) at ``t_ns`` can follow the last plausible one;
        it then becomes the reference."""
        dt = t_ns - self._t_ns
        if self._raw is not None and dt <= self.timeout_ns:
            if abs(raw - self._raw) > self._raw_per_ns * max(dt, 0) + self.SLACK_LSB:
                self.refused += 1
                return False
        self._raw, self._t_ns = raw, t_ns
        return True
