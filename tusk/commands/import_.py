"""``tusk import``: convert a lab's or a flight's logs into the run format with a mapping file."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

from ..errors import TuskError
from ..runs import ROLES
from . import add_common, emit_json, format_table

EPILOG = """\
FILE is a CSV or Parquet table, a ROS 1 bag (.bag), a ROS 2 bag (its folder, or a .db3), an MCAP
file (.mcap) or a PX4 ULog (.ulg). MAP is a TOML file that names, per tusk column, where it comes
from (a column, or a topic and field), its unit (Torr, inH2O, psi, kPa, lbf, lbf ft, rad, rad/s,
pwm, ...; converted to tusk's), a sign, and how it is resampled onto the run's clock (linear,
nearest, zoh). The runs go to DIR as a campaign folder; every channel's original rate, span and
largest gap are printed and kept in the run's sidecar. See docs/interop.md.

examples:
  tusk import --inspect flight.ulg
  tusk import flight.ulg --map examples/maps/px4_ulog.toml --out flight/
  tusk import lab_*.csv --map my_daq.toml --out campaign/ --role validation
"""


def register(commands) -> None:
    p = commands.add(
        "import",
        "convert CSV, Parquet, ROS bags, MCAP and PX4 ULog logs into tusk runs with a map",
        description=EPILOG,
    )
    p.add_argument("files", nargs="+", type=Path, metavar="FILE", help="logs to import")
    p.add_argument("--map", type=Path, metavar="MAP.toml", help="the import map")
    p.add_argument("--out", type=Path, metavar="DIR", help="campaign folder to write")
    p.add_argument(
        "--inspect",
        action="store_true",
        help="list what each FILE holds (columns, or topics with fields, rates, durations); "
        "with --map, a table's rates are on the map's time column",
    )
    p.add_argument(
        "--format",
        choices=("csv", "parquet", "ros1", "ros2", "mcap", "ulog"),
        help="the files' format (default: the map's, else by file name)",
    )
    p.add_argument(
        "--role", choices=ROLES, help="role of every imported run (overrides the map's [run])"
    )
    p.add_argument(
        "--tunnel-speed", type=float, metavar="MPS", help="tunnel speed of every run [m/s]"
    )
    add_common(p)
    p.set_defaults(func=run)


def _inspect(args) -> int:
    from ..interop import inspect, read_map

    imap = read_map(args.map) if args.map is not None else None  # its time column, for tables
    payload = {}
    for path in args.files:
        streams = inspect(path, args.format, imap)
        print(f"{path}: {len(streams)} {'streams' if len(streams) != 1 else 'stream'}")
        rows = [
            [s.name, s.kind, s.samples, s.rate_hz, s.duration_s, len(s.fields)] for s in streams
        ]
        print(format_table(["name", "type", "samples", "rate Hz", "duration s", "fields"], rows))
        for s in streams:
            if s.fields:
                print(f"  {s.name}: {', '.join(s.fields)}")
        payload[str(path)] = [s.as_dict() for s in streams]
    emit_json(args, {"inspect": payload})
    return 0


def _print_result(result) -> None:
    c = result.clock
    how = (
        f"uniform {c['rate_hz']:g} Hz"
        if c["kind"] == "uniform"
        else f"the samples of '{c['channel']}'"
    )
    print(
        f"{result.source['file']} ({result.source['format']}) -> run '{result.run.name}': "
        f"{c['samples']} samples over {c['end_s'] - c['start_s']:.3f} s, clock {how}"
    )
    rows = [
        [r.name, r.source, r.samples, r.rate_hz, r.largest_gap_s, r.method]
        for r in result.channels
    ]
    print(format_table(["column", "from", "samples", "rate Hz", "largest gap s", "method"], rows))


def run(args: argparse.Namespace) -> int:
    if args.inspect:
        return _inspect(args)
    if args.map is None or args.out is None:
        raise TuskError("tusk import needs --map MAP.toml and --out DIR (or --inspect)")
    from dataclasses import replace

    from ..interop import import_logs, read_map
    from ..interop.sources import LogImportWarning

    imap = read_map(args.map)
    if args.format:
        imap = replace(imap, format=args.format)
    meta = {}
    if args.role:
        meta["role"] = args.role
    if args.tunnel_speed is not None:
        meta["tunnel_speed_mps"] = args.tunnel_speed
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", LogImportWarning)
        results = import_logs(args.files, imap, args.out, meta=meta)
    for result in results:
        _print_result(result)
    for w in caught:
        print(f"tusk: warning: {w.message}")
    print(f"wrote {len(results)} run(s) to {args.out}/ (campaign.json)")
    emit_json(args, {"out": str(args.out), "runs": [r.as_dict() for r in results]})
    return 0
