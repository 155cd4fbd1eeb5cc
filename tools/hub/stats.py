"""What the hub counts: clients, frames in and out, bad input by kind, throttling, drops by reason."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

#: why the hub closed a client itself (a client closing its own connection is not a drop)
DROP_REASONS = ("slow_reader", "garbage", "flood", "hub_full", "handshake_timeout", "pending_evicted",
                "bad_token", "socket_error", "internal_error")
#: the kinds of bad input (every one gets ``< error ... >`` and counts toward max_bad_commands)
BAD_KINDS = ("stray_close", "outside_brackets", "oversized", "malformed_send", "malformed_command",
             "unknown_command", "wrong_state", "unsupported", "command_rate")


@dataclass
class HubStats:
    """Counters of one hub since it started; ``snapshot()`` gives a consistent copy.

    ``frames_out`` counts deliveries queued to receivers (a frame fanned out to three clients
    counts three times); ``frames_in`` counts valid ``send`` commands. ``clients_reserved``
    counts connections that presented the hub's token, ``auth_failed`` wrong tokens.
    ``throttles`` counts the times a client over its share of a shared bus was held back,
    ``throttled_s`` how long in all; ``backpressure_holds`` the times a receiver that fell
    behind held back a sender over its share.
    """

    clients_accepted: int = 0
    clients_connected: int = 0
    clients_closed: int = 0
    clients_reserved: int = 0
    auth_failed: int = 0
    frames_in: int = 0
    frames_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    bad_commands: int = 0
    incomplete_at_close: int = 0
    peak_clients: int = 0
    peak_pending: int = 0
    peak_out_bytes: int = 0
    throttles: int = 0
    throttled_s: float = 0.0
    backpressure_holds: int = 0
    bad_kinds: dict[str, int] = field(default_factory=lambda: dict.fromkeys(BAD_KINDS, 0))
    drops: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))

    def snapshot(self) -> "HubStats":
        return dataclasses.replace(self, drops=dict(self.drops), bad_kinds=dict(self.bad_kinds))

    def as_dict(self) -> dict[str, object]:
        d = dataclasses.asdict(self)
        d["throttled_s"] = round(self.throttled_s, 6)
        return d

    def summary(self) -> str:
        """One line for the log or stderr at shutdown."""
        drops = ", ".join(f"{k} {v}" for k, v in self.drops.items() if v) or "none"
        bad = ", ".join(f"{k} {v}" for k, v in self.bad_kinds.items() if v)
        return (f"clients {self.clients_accepted} (peak {self.peak_clients}, reserved "
                f"{self.clients_reserved}), frames in {self.frames_in}, frames out "
                f"{self.frames_out}, bad commands {self.bad_commands}{f' ({bad})' if bad else ''}, "
                f"incomplete at close {self.incomplete_at_close}, throttled {self.throttles} times "
                f"({self.throttled_s:.3f} s), held back {self.backpressure_holds} times, drops: {drops}")
