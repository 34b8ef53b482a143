"""Build and run the firmware's host programs (firmware/host/) with a C compiler.

``peer`` runs the firmware's own protocol, safety and device code behind a pseudo-terminal with
simulated sensors, so the host side is tested against the microcontroller logic itself;
``check`` runs that code on conformance vectors; ``sketch_check`` runs the Teensy sketch itself
against stand-ins for the Arduino API. They need a source checkout (the firmware/ folder next
to the package), gcc or cc, and for the sketch g++ or c++.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

from ...errors import ConfigError
from ..device.process import PtyProcess

FIRMWARE_DIR = Path(__file__).resolve().parents[3] / "firmware"
SOURCES = ("src/tusk_protocol.c", "src/tusk_safety.c", "src/tusk_device.c")
PROGRAMS = {"peer": "host/peer.c", "check": "host/check.c"}
SKETCH = "teensy/tusk_teensy/tusk_teensy.ino"
SKETCH_CHECK = "host/sketch_check.cpp"  # runs SKETCH against host/arduino/ stand-ins
# the same warnings as firmware/Makefile: the code must stay clean for the Teensy build too
CFLAGS = (
    "-std=c99",
    "-O2",
    "-Wall",
    "-Wextra",
    "-Wpedantic",
    "-Wshadow",
    "-Wconversion",
    "-Wno-sign-conversion",
    "-Werror",
)


def find_compiler(cxx: bool = False) -> str | None:
    """Path of ``$CC``, gcc or cc (``cxx``: ``$CXX``, g++ or c++), or None where there is none."""
    names = (os.environ.get("CXX"), "g++", "c++") if cxx else (os.environ.get("CC"), "gcc", "cc")
    for name in names:
        if name and (path := shutil.which(name)):
            return path
    return None


def _run(cmd: list[str], what: str) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise ConfigError("cc", f"compiling {what} failed:\n{proc.stderr}")


def _stale(target: Path, sources: list[Path]) -> bool:
    return not target.is_file() or target.stat().st_mtime < max(p.stat().st_mtime for p in sources)


def build(
    out_dir: str | Path,
    *,
    firmware_dir: str | Path = FIRMWARE_DIR,
    cc: str | None = None,
    cxx: str | None = None,
) -> dict[str, Path]:
    """Compile ``peer`` and ``check`` into ``out_dir`` (each skipped when up to date), and
    ``sketch_check`` (the Teensy sketch on host stand-ins) where a C++ compiler exists.

    Raises
    ------
    ConfigError
        Without a C compiler or a firmware/ folder, or when compilation fails (with its output).
    """
    firmware_dir = Path(firmware_dir)
    cc = cc or find_compiler()
    if cc is None:
        raise ConfigError("cc", "no C compiler found (install gcc or set $CC)")
    if not (firmware_dir / SOURCES[0]).is_file():
        raise ConfigError(
            "firmware_dir",
            f"{firmware_dir} has no {SOURCES[0]}; the firmware "
            "sources come with a source checkout of tusk",
        )
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    headers = sorted((firmware_dir / "src").glob("*.h"))
    objects = []
    for source in SOURCES:
        obj = out_dir / (Path(source).stem + ".o")
        if _stale(obj, [firmware_dir / source, *headers]):
            _run([cc, *CFLAGS, "-c", "-o", str(obj), str(firmware_dir / source)], source)
        objects.append(obj)
    built = {}
    for name, main in PROGRAMS.items():
        exe = out_dir / name
        if _stale(exe, [firmware_dir / main, *objects, *headers]):
            _run(
                [cc, *CFLAGS, "-o", str(exe), str(firmware_dir / main), *map(str, objects), "-lm"],
                main,
            )
        built[name] = exe
    cxx = cxx or find_compiler(cxx=True)
    if cxx is not None:
        exe = out_dir / "sketch_check"
        inputs = [
            firmware_dir / SKETCH_CHECK,
            firmware_dir / SKETCH,
            *sorted((firmware_dir / "host" / "arduino").glob("*.h")),
        ]
        if _stale(exe, [*inputs, *objects]):
            _run(
                [
                    cxx,
                    "-std=c++17",
                    "-O2",
                    "-Wall",
                    "-Wextra",
                    "-Werror",
                    f"-I{firmware_dir / 'host' / 'arduino'}",
                    f"-I{firmware_dir / 'src'}",
                    "-o",
                    str(exe),
                    str(firmware_dir / SKETCH_CHECK),
                    *map(str, objects),
                    "-lm",
                ],
                SKETCH,
            )
        built["sketch_check"] = exe
    return built


class CPeer(PtyProcess):
    """The C ``peer`` in a subprocess; ``path`` is its pty (or ``link`` when given).

    Parameters
    ----------
    exe : the built ``peer``.
    link : create this symlink to the pty (a stable device name that disappears with the peer).
    **options : peer options without the dashes, e.g. ``rate=400, watchdog_ms=50,
        fault="flip", fault_every=5, clock_start_us=4294000000``.
    """

    def __init__(self, exe: str | Path, *, link: str | Path | None = None, **options) -> None:
        argv = [str(exe)]
        if link is not None:
            argv += ["--link", str(link)]
        for key, value in options.items():
            argv += [f"--{key.replace('_', '-')}", str(value)]
        super().__init__(argv)
