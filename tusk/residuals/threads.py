"""Hold OpenBLAS to one thread while the diagnosis runs.

The diagnosis does thousands of small, tall-and-skinny matrix products (features against a basis
of ~100 columns). OpenBLAS spreads each over its threads, which then wait for one another: on
two cores that cost 12 times the CPU time of one thread (measured: 16 ms vs 1.3 ms per product of
9600 x 100 by 9600 x 6) and worse when other processes share the cores. ``threadpoolctl`` does
this when installed; otherwise the thread count is set through the OpenBLAS libraries numpy and
scipy have loaded (found in /proc/self/maps; elsewhere this is a no-op).
"""

from __future__ import annotations

import contextlib
import ctypes
from pathlib import Path

_SETTERS = (
    "scipy_openblas_set_num_threads64_",
    "scipy_openblas_set_num_threads",
    "openblas_set_num_threads64_",
    "openblas_set_num_threads",
)


def _openblas_libs() -> list[tuple]:
    maps = Path("/proc/self/maps")
    if not maps.is_file():
        return []
    paths = sorted(
        {
            line.split()[-1]
            for line in maps.read_text().splitlines()
            if "openblas" in line.lower() and line.split()[-1].startswith("/")
        }
    )
    out = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _SETTERS:
            setter = getattr(lib, name, None)
            getter = getattr(lib, name.replace("_set_", "_get_"), None)
            if setter is not None and getter is not None:
                out.append((setter, getter))
                break
    return out


@contextlib.contextmanager
def single_blas_thread():
    """Context in which BLAS uses one thread; the previous setting is restored after."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        threadpool_limits = None
    if threadpool_limits is not None:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
        return
    libs = _openblas_libs()
    before = [int(get()) for _, get in libs]
    for set_, _ in libs:
        set_(1)
    try:
        yield
    finally:
        for (set_, _), n in zip(libs, before, strict=True):
            set_(n)
