"""``tusk tunnel ...``: the virtual wind tunnel.

``tusk tunnel simulate`` generates a campaign (runs in the run format) in the virtual tunnel;
``tusk tunnel serve`` (added with the onboard loop) runs the tunnel behind a pseudo-terminal.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from . import add_common, emit_json, format_table

GROUP_HELP = (
    "the virtual wind tunnel: `simulate` generates campaigns (probe calibration, "
    "training, validation, tracking runs) with switchable physical and undeclared "
    "effects; `serve` runs the tunnel as a serial device"
)

SIMULATE_DESCRIPTION = """\
Generate a campaign in the virtual wind tunnel and write it as a campaign folder (CSV runs with
JSON sidecars and campaign.json, the run format every tusk command reads).

The tunnel: a Slow Ultra Stick on a two-axis rig (alpha, beta) with a gust vane upstream on the
right, two five-hole probes on wing-tip booms, seven wing taps on the right wing, four servos
and a six-axis balance. Every effect (servo and tubing dynamics, stall, unsteady lift, the
vane's vortices and wake, noise, and the undeclared effects `tusk diagnose` looks for) is
switched and parameterized by --config, a JSON file such as

  {"preset": "clean", "actuator_dynamics": {"enabled": true, "lag_s": 0.05}}

(presets: paper, clean, ideal). The effective config and the seed go into every sidecar.

Campaign `paper`: probe calibration grids (8, 10, 12 m/s, alpha and beta in -10..10 deg, with
and without gust), force-model training at 10 m/s, validation Stage I and II at 7, 9, 10 and
14 m/s, and force-tracking set-ups. --quick writes a small version of the same design.

examples:
  tusk tunnel simulate --campaign paper --out data/paper
  tusk tunnel simulate --campaign paper --out data/quick --quick --seed 3
  tusk tunnel simulate --campaign paper --out data/lag --config lag.json --json summary.json
"""


def register(commands) -> None:
    commands.group("tunnel", GROUP_HELP)
    p = commands.add(
        "simulate",
        "generate a campaign in the virtual tunnel",
        group="tunnel",
        description=SIMULATE_DESCRIPTION,
    )
    p.add_argument("--campaign", default="paper", help="campaign to generate (default: paper)")
    p.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="campaign folder to write"
    )
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default: 0)")
    p.add_argument(
        "--config",
        metavar="FILE",
        help="effect config: JSON file or preset name (paper, clean, ideal)",
    )
    p.add_argument("--quick", action="store_true", help="the small version of the campaign")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="processes to use; the data do not depend on it (default: up to 2)",
    )
    add_common(p, json_help="also write a summary (runs, sizes, timing) as JSON")
    p.set_defaults(func=simulate)


def simulate(args: argparse.Namespace) -> int:
    from ..runs import write_campaign
    from ..tunnel import TunnelConfig, simulate_campaign

    config = TunnelConfig.coerce(args.config)
    start = time.perf_counter()
    campaign = simulate_campaign(
        args.campaign,
        seed=args.seed,
        config=config,
        quick=args.quick,
        quiet=args.quiet,
        workers=args.workers if args.workers is not None else min(2, os.cpu_count() or 1),
    )
    generated = time.perf_counter() - start
    write_campaign(campaign, args.out)
    total = time.perf_counter() - start
    rows = [
        [r.name, r.role, r.meta.get("tunnel_speed_mps"), r.meta.get("stage", ""), len(r)]
        for r in campaign.runs
    ]
    print(format_table(["run", "role", "V [m/s]", "stage", "samples"], rows, floatfmt=".0f"))
    samples = sum(len(r) for r in campaign.runs)
    print(
        f"\n{len(rows)} runs, {samples} samples, config '{config.name}' "
        f"(undeclared effects on: {', '.join(config.enabled_families()) or 'none'}), "
        f"seed {args.seed}"
    )
    print(f"generated in {generated:.1f} s, written to {args.out} in {total - generated:.1f} s")
    emit_json(
        args,
        {
            "campaign": campaign.name,
            "out": str(args.out),
            "seed": args.seed,
            "quick": args.quick,
            "config": config.to_dict(),
            "samples": samples,
            "generate_s": generated,
            "total_s": total,
            "runs": [
                {
                    "name": r[0],
                    "role": r[1],
                    "tunnel_speed_mps": r[2],
                    "stage": r[3] or None,
                    "samples": r[4],
                }
                for r in rows
            ],
        },
    )
    return 0
