"""The table-driven profile 11 CRC (dbc.e2e.crc8, used by protect / check_crc / integrity)
byte for byte against the autosar-e2e library it replaced on the hot path."""

from __future__ import annotations

import random

import e2e.p11 as p11
import pytest

from dbc.e2e import DATA_IDS, E2EStatus, check_crc, crc8, integrity, protect

_BOTH = p11.E2E_P11_DATAID_BOTH
_IDS = sorted(set(DATA_IDS.values()) | {0x000, 0x0FF, 0x100, 0x7FF, 0xFFFF, 0x1234})


def _lib_protect(data_id: int, buf: bytearray, counter: int) -> bytearray:
    out = bytearray(buf)
    out[1] = (out[1] & 0xF0) | counter
    p11.e2e_p11_protect(out, data_id, data_id_mode=_BOTH, increment_counter=False)
    return out


def _lib_check(data_id: int, data: bytes) -> bool:
    return bool(p11.e2e_p11_check(bytearray(data), data_id, data_id_mode=_BOTH))


@pytest.mark.parametrize("data_id", _IDS)
def test_protect_and_check_equal_the_library(data_id):
    rng = random.Random(data_id)
    for _ in range(3000):
        n = rng.randint(2, 8)
        payload = bytearray(rng.randbytes(n))
        counter = rng.randrange(15)
        buf = bytearray(payload)
        protect(data_id, buf, counter)
        assert buf == _lib_protect(data_id, payload, counter)
        assert buf[0] == crc8(data_id, buf)
        # the protected frame, a corrupted copy, a random one and the invalid counter 15
        bad = bytearray(buf)
        bad[rng.randrange(n)] ^= 1 << rng.randrange(8)
        c15 = bytearray(buf)
        c15[1] |= 0x0F
        c15[0] = crc8(data_id, c15)  # a correct CRC over counter 15: the library fails it
        for data in (bytes(buf), bytes(bad), rng.randbytes(n), bytes(c15)):
            lib = _lib_check(data_id, data)
            assert check_crc(data_id, data) is lib
            assert check_crc(data_id, bytearray(data)) is lib
            assert integrity(data_id, n, data) is (E2EStatus.OK if lib else E2EStatus.WRONGCRC)
            assert integrity(data_id, n + 1, data) is E2EStatus.WRONGLENGTH


def test_every_byte_value_at_every_position():
    data_id = DATA_IDS[next(iter(DATA_IDS))]
    base = bytearray(8)
    for pos in range(1, 8):
        for v in range(256):
            buf = bytearray(base)
            buf[pos] = v
            if pos == 1:
                counter = v & 0x0F
                if counter == 15:
                    continue
            else:
                counter = 3
            protect(data_id, buf, counter)
            assert buf == _lib_protect(data_id, buf, counter)
            assert check_crc(data_id, bytes(buf)) and _lib_check(data_id, bytes(buf))
