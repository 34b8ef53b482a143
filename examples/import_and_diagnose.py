# /// script
# requires-python = ">=3.10"
# dependencies = ["tusk-control[torch,interop]"]
# ///
"""Import a log and diagnose it.

A lab's ROS system records a tunnel run as an MCAP bag (probe and tap pressures, servo commands
in radians, the balance's wrench in ROS's FLU frame, air density; each topic at its own rate).
`tusk import` with the map examples/maps/tusk_bag.toml turns it back into a tusk run (units,
signs, one clock; each topic's rate and largest gap reported), and tusk.residuals diagnoses the
model on it, as `tusk diagnose MODEL DIR` would on the imported campaign. The recorded runs fly
the controller set-up `--controller FILE` (default the one `tusk track` flies).

python examples/import_and_diagnose.py [--model FILE --data DIR] [--controller FILE] [--quick]
    [--out DIR]
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from common import campaign_and_model, controller_setup, parse, parser

from tusk.interop import import_logs, read_map
from tusk.interop.rosbag_ import write_bag
from tusk.residuals import before_after, diagnose
from tusk.runs import WRENCH
from tusk.tracking import track_run
from tusk.tunnel import TunnelConfig

MAP = Path(__file__).resolve().parent / "maps" / "tusk_bag.toml"
SLOW = {"actuator_dynamics.enabled": True, "actuator_dynamics.strength": 2.0}


def main(argv=None) -> dict:
    p = parser(__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, help="folder for the bags and the campaign (default: temp)")
    args = parse(p, argv)
    controller = controller_setup(args)
    campaign, model = campaign_and_model(args)
    out = args.out or Path(tempfile.mkdtemp(prefix="tusk-import-"))
    setups = [r for r in campaign.by_role("tracking") if r.name.startswith("track_v10")]
    setups = setups[:1] if args.quick else setups
    config = TunnelConfig.coerce(setups[0].meta.get("effects")).updated(SLOW)
    bags = []
    for s in setups:  # the recording: air data at a tenth of the probes' rate
        run = track_run(model, s, controller=controller, config=config, seed=100, name=s.name)
        bags.append(write_bag(run, out / s.name, storage="mcap", every={"/air/density": 10}))
    results = import_logs([next(b.glob("*.mcap")) for b in bags], read_map(MAP), out / "imported")
    for r in results:
        by_rate: dict[float, list[str]] = {}
        for c in r.channels:
            by_rate.setdefault(round(c.rate_hz), []).append(c.name)
        rates = "; ".join(
            f"{hz} Hz: {len(names)} channels ({names[0]}, ...)" for hz, names in by_rate.items()
        )
        print(f"imported {r.run.name}: {len(r.run)} samples on the probes' clock; {rates}")
    imported = [r.run for r in results]
    d = diagnose(model, imported)
    ba = before_after(d)
    print(f"verdict on the imported runs: {d.verdict} ({[e.family for e in d.effects]})")
    print(
        f"held-out RMSE {ba.rmse_before['aggregate']:.4f} -> {ba.rmse_after['aggregate']:.4f}"
        f" (N, N m); campaign in {out / 'imported'}"
    )
    assert all(np.isfinite(r.matrix(WRENCH)).all() for r in imported)
    return {"results": results, "verdict": d.verdict}


if __name__ == "__main__":
    main()
