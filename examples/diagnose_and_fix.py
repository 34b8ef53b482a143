# /// script
# requires-python = ">=3.10"
# dependencies = ["tusk-control[torch]"]
# ///
"""Diagnose recorded runs and fly the fix.

A model trained in the tunnel flies tracking runs in a tunnel whose servos are twice as slow as
in its training data (delay, lag, backlash doubled, rate halved): an effect the model does not
declare. tusk.residuals finds the residual of the model on those recorded runs, traces it to
actuator dynamics, estimates the servo (delay, lag, rate) and reports the held-out error before
and after adding it; then the set-up is flown again with the lag-aware command built from the
estimate, beside the same flight without it (same tunnel seed). Every flight flies the one
controller set-up (`--controller FILE`, default the one `tusk track` flies).

python examples/diagnose_and_fix.py [--model FILE --data DIR] [--controller FILE] [--quick]
"""

from __future__ import annotations

from common import campaign_and_model, controller_setup, parse, parser

from tusk.residuals import augmented_model, before_after, diagnose
from tusk.residuals.closing import tracking_before_after
from tusk.tracking import track_run
from tusk.tunnel import TunnelConfig

SLOW = {"actuator_dynamics.enabled": True, "actuator_dynamics.strength": 2.0}


def main(argv=None) -> dict:
    args = parse(parser(__doc__.split("\n\n")[0]), argv)
    controller = controller_setup(args)
    campaign, model = campaign_and_model(args)
    setups = [r for r in campaign.by_role("tracking") if r.name.startswith("track_v10")]
    config = TunnelConfig.coerce(setups[0].meta.get("effects")).updated(SLOW)
    recorded = [
        track_run(model, s, controller=controller, config=config, seed=100, name=f"{s.name}_slow")
        for s in setups
    ]
    d = diagnose(model, recorded)
    ba = before_after(d)
    print(f"verdict: {d.verdict}; effects: {[e.family for e in d.effects]}")
    before, after = ba.rmse_before["aggregate"], ba.rmse_after["aggregate"]
    print(f"held-out RMSE of the model's wrench {before:.4f} -> {after:.4f} (N, N m)")
    augmented = augmented_model(d)  # a wrench model: the base model with the fix applied
    actuator = augmented.servo  # the servo estimate (a ServoModel), for the controller
    result = {"verdict": d.verdict, "before_after": ba, "actuator": actuator, "tracking": None}
    if actuator is None:
        print("no servo effect found: nothing to fly")
        return result
    print(f"servo estimate: {actuator.to_dict()}")
    flown = tracking_before_after(
        model,
        setups,
        actuator,
        config=config,
        seed=101,
        controller=controller,
        after_model=augmented,
    )
    print(
        f"tracking RMSE base model / augmented model with the lag-aware command: "
        f"{flown['before']['overall']['rmse']:.4f} / {flown['after']['overall']['rmse']:.4f}"
    )
    result["tracking"] = flown
    return result


if __name__ == "__main__":
    main()
