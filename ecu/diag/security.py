"""SecurityAccess (UDS 0x27) level 1: seed and key, attempt counting, a delay after too many.

The key function is public on purpose (a SIL ECU guards its calibration against mistakes,
not against an attacker; a production ECU keeps its secret in the tester's seed-key DLL):

    key = rotl32(seed XOR KEY_MASK, 7) + KEY_ADD   (mod 2**32, big-endian on the wire)

with :data:`KEY_MASK` and :data:`KEY_ADD` below; :func:`key_for_seed` computes it and
``cdc-sil diag unlock`` uses the same function. Seeds come from a xorshift32 generator
stirred with the request time, never 0 (a zero seed means "already unlocked").

After :attr:`SecurityConfig.max_attempts` wrong keys the next request is refused with
exceededNumberOfAttempts and every request within :attr:`SecurityConfig.delay_ns` after it
with requiredTimeDelayNotExpired. The failed-attempt count is kept in the NVM image, so a
reset does not reopen the door; a power-on with the count exceeded starts with the delay.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from ecu.diag.errors import DiagError

KEY_MASK = 0x5A3C_96E1
KEY_ADD = 0x1F2E_3D4C
_M32 = 0xFFFF_FFFF


def key_for_seed(seed: int) -> int:
    """The level-1 key of a 32-bit ``seed`` (see the module doc)."""
    x = (seed ^ KEY_MASK) & _M32
    x = ((x << 7) | (x >> 25)) & _M32
    return (x + KEY_ADD) & _M32


@dataclass(frozen=True, kw_only=True)
class SecurityConfig:
    """Attempts and delay of SecurityAccess.

    Attributes
    ----------
    max_attempts : int
        Wrong keys accepted before the delay, 1..15.
    delay_ns : int
        Lock-out time after the last allowed wrong key [ns] (10 s: the usual OEM value).
    """

    max_attempts: int = 3
    delay_ns: int = 10_000_000_000

    def __post_init__(self) -> None:
        if not isinstance(self.max_attempts, int) or not 1 <= self.max_attempts <= 15:
            raise DiagError(f"max_attempts must be an int in [1, 15], got {self.max_attempts!r}")
        if not isinstance(self.delay_ns, int) or self.delay_ns < 0:
            raise DiagError(f"delay_ns must be a non-negative int [ns], got {self.delay_ns!r}")


class SecurityResult(enum.IntEnum):
    """Outcome of a SecurityAccess request (the NRC the server answers with, 0 = positive)."""

    OK = 0x00
    SEQUENCE_ERROR = 0x24  #: requestSequenceError: a key without a seed
    INVALID_KEY = 0x35  #: invalidKey
    EXCEEDED_ATTEMPTS = 0x36  #: exceededNumberOfAttempts
    DELAY_NOT_EXPIRED = 0x37  #: requiredTimeDelayNotExpired


class SecurityAccess:
    """Level-1 seed/key state (locked at power-on, in every session change and reset)."""

    def __init__(self, config: SecurityConfig | None = None, *, failed_attempts: int = 0) -> None:
        self.config = SecurityConfig() if config is None else config
        self.failed_attempts = min(int(failed_attempts), self.config.max_attempts)
        self.unlocked = False
        self._seed: int | None = None
        self._state = 0x2F6E_2B1D
        self._delay_until_ns: int | None = None
        self._delay_from_power_on = self.failed_attempts >= self.config.max_attempts

    def lock(self) -> None:
        """Back to locked (session change, reset, S3 timeout)."""
        self.unlocked = False
        self._seed = None

    def _delay_active(self, t_ns: int) -> bool:
        if self._delay_from_power_on:  # the first request after power-on starts the delay
            self._delay_from_power_on = False
            self._delay_until_ns = t_ns + self.config.delay_ns
        return self._delay_until_ns is not None and t_ns < self._delay_until_ns

    def request_seed(self, t_ns: int) -> tuple[SecurityResult, int]:
        """Seed for level 1 at ``t_ns`` [ns]: (OK, seed), (OK, 0) when unlocked, or the refusal."""
        if self._delay_active(t_ns):
            return SecurityResult.DELAY_NOT_EXPIRED, 0
        if self.unlocked:
            return SecurityResult.OK, 0
        x = (self._state ^ (t_ns & _M32) ^ (t_ns >> 32)) & _M32 or 0x1234_5678
        for _ in range(3):  # xorshift32
            x ^= (x << 13) & _M32
            x ^= x >> 17
            x ^= (x << 5) & _M32
        self._state = x
        self._seed = x or 1
        return SecurityResult.OK, self._seed

    def send_key(self, t_ns: int, key: int) -> SecurityResult:
        """Check ``key`` against the last seed; unlocks on a match."""
        if self._delay_active(t_ns):
            return SecurityResult.DELAY_NOT_EXPIRED
        if self._seed is None:
            return SecurityResult.SEQUENCE_ERROR
        seed, self._seed = self._seed, None
        if key == key_for_seed(seed):
            self.unlocked = True
            self.failed_attempts = 0
            return SecurityResult.OK
        self.failed_attempts = min(self.failed_attempts + 1, self.config.max_attempts)
        if self.failed_attempts >= self.config.max_attempts:
            self._delay_until_ns = t_ns + self.config.delay_ns
            self.failed_attempts = self.config.max_attempts
            return SecurityResult.EXCEEDED_ATTEMPTS
        return SecurityResult.INVALID_KEY
