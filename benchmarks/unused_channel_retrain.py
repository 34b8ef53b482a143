"""The unused-channel fix applied by retraining: the tunnel's ``unused-channel`` effect (a running
motor loads the balance through ``motor_rpm``) in the study's shortened paper schedules, the base
model ``affine-sym`` trained as usual and again with ``--inputs +motor_rpm``
(``TrainConfig(extra_inputs=("motor_rpm",))``), both evaluated on the validation runs.

Usage::

    python benchmarks/unused_channel_retrain.py --seed 11 --strength 1 --json out.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.diagnose_study import _calibration, _tunnel_specs  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--strength", type=float, default=1.0)
    ap.add_argument("--cache", type=Path, default=Path("study-retrain"))
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)

    from tusk.learning import TrainConfig, evaluate, fit
    from tusk.residuals.base import FiniteFlow
    from tusk.runs import Campaign
    from tusk.tunnel import TunnelConfig, simulate_run

    cfg = TunnelConfig.preset("clean").with_effect("unused-channel", args.strength)
    _, specs = _tunnel_specs()
    camp = Campaign("unused-channel", [simulate_run(s, cfg, args.seed) for s in specs], {})
    cal = _calibration(args.cache / "calibration.safetensors")
    out = {"seed": args.seed, "strength": args.strength, "models": {}}
    for label, extra in (("base", ()), ("+motor_rpm", ("motor_rpm",))):
        t0 = time.perf_counter()
        model = fit(
            camp,
            "affine-sym",
            calibration=FiniteFlow(cal),
            seed=args.seed,
            quiet=True,
            config=TrainConfig(extra_inputs=extra),
        )
        model.calibration = FiniteFlow(cal)
        ev = evaluate(model, camp)
        out["models"][label] = {
            "rmse": ev["overall"]["rmse"],
            "rmse_per_channel": ev["overall"]["rmse_per_channel"],
            "train_s": time.perf_counter() - t0,
        }
        print(
            f"{label}: validation RMSE {ev['overall']['rmse']:.4g} (6-D), Fx "
            f"{ev['overall']['rmse_per_channel'][0]:.4g} N",
            flush=True,
        )
    b, a = out["models"]["base"]["rmse"], out["models"]["+motor_rpm"]["rmse"]
    print(f"retrained with +motor_rpm: {b:.4g} -> {a:.4g} ({100 * (a - b) / b:+.1f} %)")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
