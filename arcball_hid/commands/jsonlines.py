"""The NDJSON lines of ``arcball-hid replay``, a whole chunk of rows at a time with numpy.

* ``q_lines(t_us, device, q)``: ``{"t":1.234567,"device":0,"q":[w,x,y,z]}`` per row;
* ``event_lines(columns, t_us, device, decoder)``: the ``--events`` line of each
  valid row of ``PointerDecoder.decode_packed`` columns.

Formatting floats one by one (``repr``) costs more than decoding and the
pipeline together, so each chunk of lines is built as a matrix with one row per
line and written out in one piece; fields shorter than their column hold NUL
bytes, dropped at the end (``bytes.translate``).  The output is plain JSON:
``tests/commands/test_jsonlines.py`` parses it back with ``json.loads``.
"""

from __future__ import annotations

import numpy as np

from arcball_hid.hidspec.decode import PointerDecoder, buttons_from_mask

# -- q lines: one column per 4 bytes of the line (a uint32 word), looked up in tables
# of the ASCII text of 0..9999, NUL where a field is shorter (the sign of a positive
# number, leading zeros, padding of literals).  Times are exact (integer microseconds
# -> "s.uuuuuu"); q components are rounded to Q_DECIMALS fixed decimals
# (``rint(q * 1e12)``, error at most 5e-13).

Q_DECIMALS = 12


def _word_table(texts: list[str]) -> np.ndarray:
    """uint32 words of 4-character ASCII texts (native byte order: the bytes land in text order)."""
    return np.frombuffer("".join(texts).encode("ascii"), dtype=np.uint32)


def _words(text: str) -> list[np.uint32]:
    """A literal as uint32 words, NUL-padded at the front to a multiple of 4 bytes."""
    return list(_word_table([text.rjust(-(-len(text) // 4) * 4, "\0")]))


_DIGITS4 = _word_table([f"{i:04d}" for i in range(10_000)])  # "0000".."9999"
_NUMBER4 = _word_table([f"{i}".rjust(4, "\0") for i in range(10_000)])  # no leading zeros: "\0\0\0" "7"
_BLANK = _NUMBER4.dtype.type(0)  # a leading group of zeros: nothing at all
_DOT2 = _word_table([f".{i:02d}\0" for i in range(100)])  # ".00\0"..".99\0"
# "[" or "," then "-" or NUL, the units digit and the point: indexed by negative * 10 + units.
_HEADS = {prefix: _word_table([f"{prefix}{sign}{units}." for sign in ("\0", "-") for units in range(10)])
          for prefix in "[,"}


def _number_words(values: np.ndarray) -> list[np.ndarray]:
    """Non-negative int64 values as columns of uint32 words of their decimal digits (no leading zeros)."""
    top = int(values.max()) if len(values) else 0
    groups = -(-len(str(top)) // 4)
    columns = []
    leading = None  # rows whose higher groups were all zero
    for g in range(groups - 1, -1, -1):
        part = values // 10 ** (4 * g) % 10_000
        if leading is None:
            columns.append(_NUMBER4[part] if g == 0 else np.where(part == 0, _BLANK, _NUMBER4[part]))
            leading = part == 0
        else:
            short = _NUMBER4[part] if g == 0 else np.where(part == 0, _BLANK, _NUMBER4[part])
            columns.append(np.where(leading, short, _DIGITS4[part]))
            leading &= part == 0
    return columns


def _text(columns: list) -> str:
    """Rows of uint32 words (each column an array or one constant word) as ASCII text, NULs dropped.

    The matrix is filled column by column as rows of its transpose, so every
    write is contiguous, then written out row-major by ``tobytes`` of the
    transposed view.
    """
    n = max(len(c) for c in columns if isinstance(c, np.ndarray))
    matrix = np.empty((len(columns), n), dtype=np.uint32)
    for j, column in enumerate(columns):
        matrix[j] = column
    return matrix.T.tobytes().translate(None, b"\0").decode("ascii")


def q_lines(t_us: np.ndarray, device: int, q: np.ndarray) -> str:
    """``{"t":1.234567,"device":0,"q":[w,x,y,z]}`` lines (newline-terminated) for rows of (t_us, q).

    ``t_us`` non-negative integer microseconds; ``q`` rows of components in [-1, 1].
    """
    n = len(t_us)
    if not n:
        return ""
    t_us = np.asarray(t_us, dtype=np.int64)
    # Components as rows (4, n): every column operation below runs on contiguous memory.
    scaled = np.rint(np.ascontiguousarray(np.asarray(q, dtype=np.float64).T) * 10.0 ** Q_DECIMALS).astype(np.int64)
    mag = np.abs(scaled)
    units = mag // 10 ** Q_DECIMALS  # unit quaternion: 0 or 1
    fraction = mag - units * 10 ** Q_DECIMALS
    head = units + np.where(scaled < 0, 10, 0)
    high = fraction // 10 ** 8
    fraction -= high * 10 ** 8
    middle = fraction // 10_000
    low = fraction - middle * 10_000
    micro = t_us % 1_000_000
    hundreds = micro // 10_000
    columns = [*_words('{"t":'), *_number_words(t_us // 1_000_000), _DOT2[hundreds],
               _DIGITS4[micro - hundreds * 10_000], *_words(f',"device":{device},"q":')]
    for k in range(4):
        columns += [_HEADS["[" if k == 0 else ","][head[k]], _DIGITS4[high[k]], _DIGITS4[middle[k]],
                    _DIGITS4[low[k]]]
    columns += _words("]}\n")
    return _text(columns)


# -- the --events lines: byte matrices side by side (fixed-width columns, NUL where shorter);
# their fields are small integers, which need no word tables.

def _literal(text: str, n: int) -> np.ndarray:
    return np.broadcast_to(np.frombuffer(text.encode(), dtype=np.uint8), (n, len(text)))


def _digits(values: np.ndarray, width: int, leading_zeros: bool) -> np.ndarray:
    """(N, width) ASCII digits of non-negative ints; without leading_zeros they become NUL (units digit kept)."""
    pow10 = 10 ** np.arange(width - 1, -1, -1, dtype=np.int64)
    column = np.asarray(values, dtype=np.int64)[:, None]
    out = (column // pow10 % 10 + 48).astype(np.uint8)
    if not leading_zeros:
        out[(column < pow10) & (pow10 > 1)] = 0
    return out


def _int_blocks(values: np.ndarray) -> list[np.ndarray]:
    values = np.asarray(values, dtype=np.int64)
    mag = np.abs(values)
    width = len(str(int(mag.max()))) if len(mag) else 1
    sign = np.where(values < 0, ord("-"), 0).astype(np.uint8)[:, None]
    return [sign, _digits(mag, width, False)]


def _time_blocks(t_us: np.ndarray) -> list[np.ndarray]:
    t_us = np.asarray(t_us, dtype=np.int64)
    seconds = t_us // 1_000_000
    width = len(str(int(seconds.max()))) if len(seconds) else 1
    return [_digits(seconds, width, False), _literal(".", len(t_us)), _digits(t_us % 1_000_000, 6, True)]


def _join(blocks: list[np.ndarray]) -> str:
    """Byte-matrix blocks side by side, as ASCII text with the NULs dropped."""
    return np.concatenate(blocks, axis=1).tobytes().translate(None, b"\0").decode("ascii")


def event_lines(columns: dict[str, np.ndarray], t_us: np.ndarray, device: int, decoder: PointerDecoder) -> str:
    """The ``--events`` lines for the valid rows of ``decode_packed`` columns."""
    rows = np.flatnonzero(columns["valid"])
    n = len(rows)
    if not n:
        return ""
    masks = columns["buttons"][rows]
    unique, inverse = np.unique(masks, return_inverse=True)
    texts = ["[" + ",".join(str(b) for b in buttons_from_mask(int(m))) + "]" for m in unique.tolist()]
    width = max(len(t) for t in texts)
    table = np.zeros((len(texts), width), dtype=np.uint8)
    for i, text in enumerate(texts):
        table[i, :len(text)] = np.frombuffer(text.encode(), dtype=np.uint8)
    blocks = [_literal('{"t":', n), *_time_blocks(t_us[rows]), _literal(f',"device":{device},"buttons":', n),
              table[inverse.ravel()]]
    for name in ("dx", "dy", "wheel", "hwheel", "x", "y"):
        if name in decoder.axes:
            blocks += [_literal(f',"{name}":', n), *_int_blocks(columns[name][rows])]
    dials = [name for name in decoder.axes if name.startswith("dial")]
    for i, name in enumerate(dials):
        blocks += [_literal(',"dials":[' if i == 0 else ",", n), *_int_blocks(columns[name][rows])]
    blocks.append(_literal("]}\n" if dials else "}\n", n))
    return _join(blocks)
