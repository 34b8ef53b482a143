"""Builders of damaged input files, shared by the bad-input tests and
``benchmarks/hardening_cases.py``: a campaign index edited in place, and a safetensors file copied
at the byte level through an edit of its tusk header and its tensors (so that files tusk itself
would refuse to write can be made).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

#: safetensors dtype tags whose bytes ``tensor_edit`` reads as floats.
FLOAT_DTYPES = {"F32": np.float32, "F64": np.float64}


def edit_index(camp: Path, edit) -> None:
    """Apply ``edit(index_dict)`` to ``camp/campaign.json`` in place."""
    path = camp / "campaign.json"
    index = json.loads(path.read_text())
    edit(index)
    path.write_text(json.dumps(index))


def rewrite_safetensors(src: Path, dst: Path, edit) -> Path:
    """Copy ``src`` to ``dst`` through ``edit(tusk_header, tensors) -> (header, tensors)``.

    ``tensors`` maps a name to ``[dtype_tag, shape, raw_bytes]``; a header returned as a string
    is written verbatim (for headers that are not valid JSON).
    """
    raw = src.read_bytes()
    n = struct.unpack("<Q", raw[:8])[0]
    head = json.loads(raw[8 : 8 + n])
    meta = head.pop("__metadata__")
    tensors = {}
    for k, v in head.items():
        a, b = v["data_offsets"]
        tensors[k] = [v["dtype"], v["shape"], raw[8 + n + a : 8 + n + b]]
    header, tensors = edit(json.loads(meta["tusk"]), tensors)
    meta["tusk"] = header if isinstance(header, str) else json.dumps(header)
    out, offset, blob = {"__metadata__": meta}, 0, b""
    for k, (dtype, shape, data) in tensors.items():
        out[k] = {"dtype": dtype, "shape": shape, "data_offsets": [offset, offset + len(data)]}
        offset += len(data)
        blob += data
    text = json.dumps(out).encode()
    text += b" " * (-len(text) % 8)  # safetensors pads its header to 8 bytes
    dst.write_bytes(struct.pack("<Q", len(text)) + text + blob)
    return dst


def tensor_edit(name: str, fn, dtype: str | None = None):
    """An edit for ``rewrite_safetensors``: tensor ``name`` through ``fn(array)``, optionally
    relabelled with another dtype tag (its bytes unchanged)."""

    def edit(header, tensors):
        d, shape, data = tensors[name]
        a = fn(np.frombuffer(data, FLOAT_DTYPES[d]).reshape(shape).copy())
        tensors[name] = [dtype or d, list(a.shape), np.ascontiguousarray(a).tobytes()]
        return header, tensors

    return edit


def header_edit(**changes):
    """An edit for ``rewrite_safetensors``: the tusk header updated with ``changes``."""
    return lambda header, tensors: ({**header, **changes}, tensors)
