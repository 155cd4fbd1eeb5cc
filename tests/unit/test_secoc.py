"""dbc.secoc: the truncated AES-128-CMAC, the freshness window, the key file."""

from __future__ import annotations

import pytest

from dbc.secoc import SecOcError, SecOcSigner, SecOcStatus, SecOcVerifier, cmac24, load_key

KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")  # NIST SP 800-38B example key
DATA_ID = 0x101


def test_cmac_is_aes_cmac_truncated_to_its_24_leading_bits() -> None:
    # NIST SP 800-38B D.1, example 2 (16-byte message): 070a16b4 6b4d4144 f79bdd9d d04a287c
    msg = bytes.fromhex("6bc1bee22e409f96e93d7e117393172a")
    assert cmac24(KEY, int.from_bytes(msg[:2], "big"), msg[2:12], int.from_bytes(msg[12:], "big")) == \
        bytes.fromhex("070a16")


def _frame(signer: SecOcSigner, fv: int, front: int = 1000) -> bytes:
    return signer.sign(bytes([0, front & 0xFF, (front >> 8) | ((1000 & 0xF) << 4), 1000 >> 4, 0, 0, 0, 0]), fv)


def test_sign_and_verify_in_lockstep_window() -> None:
    s, v = SecOcSigner(KEY, DATA_ID), SecOcVerifier(KEY, DATA_ID, window=0)
    f = _frame(s, 300)
    assert f[4] == 300 % 256
    assert v.verify(f, 300).status is SecOcStatus.OK and v.verify(f, 300).freshness == 300
    assert v.verify(f, 301).status is SecOcStatus.NOT_FRESH  # one cycle late: outside the window
    v.accept(300)
    assert v.verify(f, 300).status is SecOcStatus.NOT_FRESH  # replay of the applied command


def test_a_changed_byte_or_a_wrong_key_fails_the_mac() -> None:
    s, v = SecOcSigner(KEY, DATA_ID), SecOcVerifier(KEY, DATA_ID)
    f = bytearray(_frame(s, 70000))
    for i in (0, 1, 2, 3, 5, 7):
        g = bytearray(f)
        g[i] ^= 0x01
        assert v.verify(bytes(g), 70000).status is SecOcStatus.MAC_FAILED, i
    other = SecOcVerifier(bytes(16), DATA_ID)
    assert other.verify(bytes(f), 70000).status is SecOcStatus.MAC_FAILED
    assert SecOcVerifier(KEY, 0x100).verify(bytes(f), 70000).status is SecOcStatus.MAC_FAILED  # data ID
    # the full freshness counts: the same frame 256 cycles later has the same FV byte
    assert v.verify(bytes(f), 70256).status is SecOcStatus.MAC_FAILED
    assert v.verify(bytes(f[:7]), 70000).status is SecOcStatus.WRONG_LENGTH


def test_realtime_window_rebuilds_the_freshness_from_8_bits() -> None:
    s, v = SecOcSigner(KEY, DATA_ID), SecOcVerifier(KEY, DATA_ID, window=50)
    f = _frame(s, 1000)
    assert [v.verify(f, c).status for c in (1000, 1020, 1050, 1051)] == \
        [SecOcStatus.OK, SecOcStatus.OK, SecOcStatus.OK, SecOcStatus.NOT_FRESH]
    assert v.verify(f, 999).status is SecOcStatus.MAC_FAILED  # from the future: rebuilt as 744
    with pytest.raises(SecOcError, match="window"):
        SecOcVerifier(KEY, DATA_ID, window=256)


def test_key_files_raw_or_hex_and_clear_errors(tmp_path) -> None:
    raw = tmp_path / "k.bin"
    raw.write_bytes(KEY)
    hexf = tmp_path / "k.hex"
    hexf.write_text("2b7e1516 28aed2a6\nabf71588 09cf4f3c\n")
    assert load_key(raw) == load_key(hexf) == KEY
    bad = tmp_path / "bad.hex"
    bad.write_text("not a key")
    with pytest.raises(SecOcError, match=r"--secoc-key .*bad.hex: need 16 raw bytes or 32 hex digits"):
        load_key(bad)
    with pytest.raises(SecOcError, match="cannot read"):
        load_key(tmp_path / "missing")
    with pytest.raises(SecOcError, match="16 bytes"):
        SecOcSigner(b"short", DATA_ID)
