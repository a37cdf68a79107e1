"""CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xor-out 0xFF), table driven."""

from __future__ import annotations


def _table() -> tuple[int, ...]:
    out = []
    for b in range(256):
        c = b
        for _ in range(8):
            c = ((c << 1) ^ 0x1D) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        out.append(c)
    return tuple(out)


_TABLE = _table()


def crc8_sae_j1850(data: bytes) -> int:
    c = 0xFF
    t = _TABLE
    for b in data:
        c = t[c ^ b]
    return c ^ 0xFF


def crc8_continue(state: int, data: bytes) -> int:
    """Finish a CRC-8/SAE-J1850 whose register after a prefix is ``state`` (see :func:`crc8_state`)."""
    c = state
    t = _TABLE
    for b in data:
        c = t[c ^ b]
    return c ^ 0xFF


def crc8_state(prefix: bytes) -> int:
    """The CRC register after ``prefix`` (before the final xor), to resume with :func:`crc8_continue`."""
    c = 0xFF
    for b in prefix:
        c = _TABLE[c ^ b]
    return c
