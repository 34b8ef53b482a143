"""Text and JSON from users' files, decoded strictly: UTF-8 (a leading byte-order mark is
dropped), anything else refused with the line it fails on; JSON without NaN, too-deep nesting or
integers too long to convert.

Every reader of a user's text file (runs, sidecars, campaign indexes, PCF files, option files,
model headers) goes through here, so a bad byte or a hostile JSON document ends in one
:class:`~tusk.errors.TuskError` that names the file, never in a traceback. The error class is the
caller's: it is called as ``error(path, problem, fix=...)``, the signature of
:class:`~tusk.errors.RunFormatError`.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

_UTF8_BOM = b"\xef\xbb\xbf"
_UTF16_BOMS = (b"\xff\xfe", b"\xfe\xff")
# A document nested deeper than this is refused before the parser recurses (Python's own
# limit, about 1000, would end in RecursionError; no tusk file nests more than a few levels).
MAX_JSON_DEPTH = 64

ErrorFactory = Callable[..., Exception]


def decode_text(data: bytes, path: str | Path, error: ErrorFactory) -> str:
    """``data`` as UTF-8 text (a byte-order mark removed); raise ``error`` naming the line."""
    if data.startswith(_UTF16_BOMS) or (len(data) > 1 and b"\x00" in data[:2]):
        raise error(path, "is UTF-16 encoded", fix="save it as UTF-8")
    if data.startswith(_UTF8_BOM):
        data = data[len(_UTF8_BOM) :]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise error(
            path,
            f"line {line}: byte 0x{data[exc.start]:02x} at offset {exc.start} is not UTF-8",
            fix="save the file as UTF-8 text",
        ) from None


def read_text(path: str | Path, error: ErrorFactory) -> str:
    """The text of the file at ``path`` (see :func:`decode_text`)."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise error(path, f"cannot be read ({exc.strerror or exc})") from None
    return decode_text(data, path, error)


_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')


def _depth(text: str) -> int:
    """Deepest nesting of ``[``/``{`` outside strings."""
    codes = np.frombuffer(_STRING.sub('""', text).encode("utf-8"), dtype=np.uint8)
    opens = (codes == ord("[")) | (codes == ord("{"))
    closes = (codes == ord("]")) | (codes == ord("}"))
    steps = opens.astype(np.int64) - closes
    return int(np.cumsum(steps).max(initial=0))


# A number as a data cell: digits, point, exponent, nan/inf; no digit separators (Python's float
# reads "1_0" as 10), no hex, ASCII digits only.
_NUMBER = re.compile(
    r"\s*[+-]?(?:\d+\.?\d*(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?|nan|inf|infinity)\s*",
    re.I | re.A,
)


def parse_number(cell: str) -> float | None:
    """The float of a data cell, or None unless it is a plain decimal number (see above)."""
    return float(cell) if _NUMBER.fullmatch(cell) else None


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{text[:20]} overflows a float")
    return value


def parse_json(text: str, path: str | Path, error: ErrorFactory):
    """The JSON value of ``text``; raise ``error`` on bad syntax, NaN/Infinity or a float that
    overflows, nesting deeper
    than :data:`MAX_JSON_DEPTH` or an integer too long for Python to convert."""
    if _depth(text) > MAX_JSON_DEPTH:
        raise error(
            path,
            f"JSON nested deeper than {MAX_JSON_DEPTH} levels",
            fix="tusk files nest a few levels; is this the right file?",
        )
    try:
        return json.loads(text, parse_constant=_refuse_constant, parse_float=_finite_float)
    except json.JSONDecodeError as exc:
        raise error(
            path, f"invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    except (ValueError, RecursionError) as exc:
        problem = str(exc).split(";")[0]
        raise error(
            path, f"invalid JSON value: {problem}", fix="write plain finite numbers"
        ) from None


def read_json(path: str | Path, error: ErrorFactory):
    """The JSON value of the file at ``path`` (:func:`read_text` then :func:`parse_json`)."""
    return parse_json(read_text(path, error), path, error)
