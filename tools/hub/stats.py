"""What the hub counts: clients, frames in and out, bad input and drops by reason."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

#: why the hub closed a client itself (a client closing its own connection is not a drop)
DROP_REASONS = ("slow_reader", "garbage", "socket_error", "internal_error", "hub_full")


@dataclass
class HubStats:
    """Counters of one hub since it started; ``snapshot()`` gives a consistent copy.

    ``frames_out`` counts deliveries queued to receivers (a frame fanned out to three clients
    counts three times); ``frames_in`` counts valid ``send`` commands.
    """

    clients_accepted: int = 0
    clients_connected: int = 0
    clients_closed: int = 0
    frames_in: int = 0
    frames_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    bad_commands: int = 0
    incomplete_at_close: int = 0
    peak_clients: int = 0
    peak_out_bytes: int = 0
    drops: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))

    def snapshot(self) -> "HubStats":
        return dataclasses.replace(self, drops=dict(self.drops))

    def as_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)

    def summary(self) -> str:
        """One line for the log or stderr at shutdown."""
        drops = ", ".join(f"{k} {v}" for k, v in self.drops.items() if v) or "none"
        return (f"clients {self.clients_accepted} (peak {self.peak_clients}), frames in "
                f"{self.frames_in}, frames out {self.frames_out}, bad commands "
                f"{self.bad_commands}, incomplete at close {self.incomplete_at_close}, "
                f"drops: {drops}")
