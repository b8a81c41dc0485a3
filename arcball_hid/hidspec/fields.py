"""Bit extraction and value scaling for HID report fields, pure.

Bits are numbered as the HID spec does (6.2.2.7 "Report Size"): little endian,
bit 0 is the least significant bit of the first byte.  A field's bits are
``bit_offset .. bit_offset + size - 1``.  Signed fields (Logical Minimum < 0)
are two's complement in ``size`` bits.

``extract``/``insert`` work on one report (bytes); ``extract_column`` on a
numpy matrix of same-layout reports (one row each), for replay speed.  The
decoder's generated code (``decode.py``) is tested against ``extract``.
"""

from __future__ import annotations

import numpy as np


def twos_complement(value: int, bits: int) -> int:
    """Read the low ``bits`` of ``value`` as a two's-complement number."""
    if bits <= 0:
        return 0
    value &= (1 << bits) - 1
    if value & (1 << (bits - 1)):
        value -= 1 << bits
    return value


def extract(data: bytes, bit_offset: int, size: int, signed: bool = False) -> int:
    """The ``size``-bit value at ``bit_offset`` of ``data``.  Raises ValueError if ``data`` is too short."""
    if size <= 0:
        return 0
    first, last = bit_offset // 8, (bit_offset + size - 1) // 8
    if last >= len(data):
        raise ValueError(f"bits {bit_offset}..{bit_offset + size - 1} are beyond a {len(data)}-byte report")
    value = (int.from_bytes(data[first:last + 1], "little") >> (bit_offset % 8)) & ((1 << size) - 1)
    return twos_complement(value, size) if signed else value


def insert(buf: bytearray, bit_offset: int, size: int, value: int) -> None:
    """Write ``value`` (masked to ``size`` bits, negative values as two's complement) into ``buf``."""
    if size <= 0:
        return
    first, last = bit_offset // 8, (bit_offset + size - 1) // 8
    if last >= len(buf):
        raise ValueError(f"bits {bit_offset}..{bit_offset + size - 1} are beyond a {len(buf)}-byte report")
    shift = bit_offset % 8
    mask = ((1 << size) - 1) << shift
    old = int.from_bytes(buf[first:last + 1], "little")
    new = (old & ~mask) | ((value << shift) & mask)
    buf[first:last + 1] = new.to_bytes(last - first + 1, "little")


def logical_to_physical(value: int, logical_min: int, logical_max: int, physical_min: int, physical_max: int) -> float:
    """Linear map of a logical value to physical units (spec 6.2.2.7); physical 0/0 means "same as logical"."""
    if physical_min == 0 and physical_max == 0:
        return float(value)
    if logical_max == logical_min:
        return float(physical_min)
    return physical_min + (value - logical_min) * (physical_max - physical_min) / (logical_max - logical_min)


def extract_column(rows: np.ndarray, bit_offset: int, size: int, signed: bool = False) -> np.ndarray:
    """``extract`` for every row of a uint8 matrix ``rows`` (shape (N, L)); int64 result.

    ``size`` must be at most 32 (the kernel's limit for a value too), so a value
    with its in-byte shift fits in 40 bits of a uint64.
    """
    if size <= 0:
        return np.zeros(len(rows), dtype=np.int64)
    if size > 32:
        raise ValueError(f"fields wider than 32 bits are not decoded (got {size})")
    first, last = bit_offset // 8, (bit_offset + size - 1) // 8
    acc = np.zeros(len(rows), dtype=np.uint64)
    for k in range(first, last + 1):
        acc |= rows[:, k].astype(np.uint64) << np.uint64(8 * (k - first))
    acc = (acc >> np.uint64(bit_offset % 8)) & np.uint64((1 << size) - 1)
    out = acc.astype(np.int64)
    if signed:
        out -= (out & (1 << (size - 1))) << 1
    return out
