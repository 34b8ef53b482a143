"""Keep large arrays on the heap while the diagnosis runs (glibc's allocator, Linux).

glibc gives an allocation above its mmap threshold (128 kB, raised as large blocks are freed, to
at most 32 MB) pages of its own, and hands them back to the kernel when the block is freed; the
next block of that size is faulted in again, page by page, each page zeroed by the kernel. The
diagnosis of a long campaign makes and frees blocks of 30-200 MB thousands of times (a long
run's features in float64, their FFTs: 350 GB allocated in all at 16x the paper campaign), all
above the 32 MB ceiling, so the page faults grow with the run length: measured, the system CPU
time was 10 % of the diagnosis at 1x and 20 % at 16x, and the FFTs of a 64,000-sample run took
four times as long per sample as with the blocks kept. Here large blocks come from the heap, and
up to ``trim_bytes`` of freed memory is kept at its top for the next one; on exit the defaults
come back and the freed memory is returned (``malloc_trim``). Elsewhere (no glibc) a no-op.
"""

from __future__ import annotations

import contextlib
import ctypes
import sys

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
_DEFAULT_BYTES = 128 * 1024  # glibc's default of both
_depth = 0


def _libc():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return None
    return libc if hasattr(libc, "mallopt") and hasattr(libc, "malloc_trim") else None


@contextlib.contextmanager
def large_arrays_on_heap(*, mmap_bytes: int = 2**30, trim_bytes: int = 2**28):
    """Blocks under ``mmap_bytes`` from the heap, up to ``trim_bytes`` of freed memory kept
    for reuse, while in the block (nested uses share the outermost one's setting)."""
    global _depth
    libc = _libc()
    if libc is None:
        yield
        return
    if _depth == 0:
        libc.mallopt(M_MMAP_THRESHOLD, int(mmap_bytes))
        libc.mallopt(M_TRIM_THRESHOLD, int(trim_bytes))
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _depth == 0:
            libc.mallopt(M_MMAP_THRESHOLD, _DEFAULT_BYTES)
            libc.mallopt(M_TRIM_THRESHOLD, _DEFAULT_BYTES)
            libc.malloc_trim(0)
