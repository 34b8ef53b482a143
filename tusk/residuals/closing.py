"""Closing the loop with a diagnosed servo: tracking before and after the lag-aware command,
and the diagnosis section of the demo report.

- :func:`tracking_before_after`: the same tracking set-up flown twice in the virtual tunnel
  (same allocator, tunnel seed): with the base model and its commands sent as they are, and
  with the augmented model, its commands led through a
  :class:`~tusk.residuals.actuator.LagAwareCommander` built from its servo estimate; tracking
  metrics of both.
- :func:`diagnosis_section`: the `tusk demo` report's section: recorded tracking runs with an
  undeclared effect, their residual, the diagnosis looped until ``none``, the effect added, the
  estimation errors before and after, and the tracking errors before and after. It returns the
  numbers and a markdown text; the demo writes them into its report.

Both need :mod:`tusk.tracking` (the closed-loop experiment) and import it when called.
"""

from __future__ import annotations

from pathlib import Path

from ..allocation.servo import ServoModel
from ..runs import Run
from .actuator import LagAwareCommander


def lag_aware_filter(servo: ServoModel, setup: Run, controller=None) -> LagAwareCommander:
    """The command filter for :func:`tusk.tracking.track_run`: ``step(u)`` and ``reset(u)``,
    clipped to the controller set-up's position limits."""
    from ..controller import ControllerSetup
    from ..tracking.setups import setup_rate_hz

    controller = controller or ControllerSetup()
    return LagAwareCommander(
        servo,
        1.0 / setup_rate_hz(setup),
        lower=min(controller.lower_deg),
        upper=max(controller.upper_deg),
    )


def tracking_before_after(
    model,
    setups: list[Run],
    servo: ServoModel,
    *,
    config=None,
    seed: int = 0,
    controller=None,
    after_model=None,
) -> dict:
    """Track every set-up with the base model, then with the augmented model whose servo
    estimate leads the commands.

    Parameters
    ----------
    model : the wrench model the allocator uses (as :func:`tusk.tracking.track_run` takes it).
    setups : tracking set-ups (role ``tracking``, see :mod:`tusk.tracking.setups`).
    servo : the diagnosed servo model (:attr:`AugmentedModel.servo`); the second flight's
        commands go through a :class:`~tusk.residuals.actuator.LagAwareCommander` built on it.
    config : tunnel config the runs are flown in (default: each set-up's own).
    seed : tunnel seed, the same for both (so the difference is the fix alone).
    controller : the controller set-up (:class:`tusk.controller.ControllerSetup`).
    after_model : the model of the second flight (the augmented model; default ``model``).

    Returns
    -------
    ``{"before": metrics, "after": metrics, "runs_before": [...], "runs_after": [...]}`` with
    :func:`tusk.tracking.tracking_metrics` of each.
    """
    from ..tracking import track_run, tracking_metrics

    after_model = model if after_model is None else after_model
    before, after = [], []
    for setup in setups:
        before.append(track_run(model, setup, config=config, seed=seed, controller=controller))
        after.append(
            track_run(
                after_model,
                setup,
                config=config,
                seed=seed,
                controller=controller,
                command_filter=lag_aware_filter(servo, setup, controller),
                name=f"{setup.name}_augmented",
            )
        )
    return {
        "before": tracking_metrics(before),
        "after": tracking_metrics(after),
        "runs_before": before,
        "runs_after": after,
    }


def diagnosis_section(
    model,
    recorded: list[Run],
    out_dir: str | Path,
    *,
    setups=None,
    config=None,
    seed: int = 0,
    controller=None,
    tracking_model=None,
    data_name: str = "recorded tracking runs",
    title: str = "a recorded tracking run with servo lag",
) -> dict:
    """The demo report's diagnosis section.

    Parameters
    ----------
    model : the base model (a ``tusk.learning`` model or a :class:`BaseModel`).
    recorded : recorded tracking runs flown with an effect the model does not declare.
    out_dir : folder for the figures (``report.md`` of the diagnosis goes there too).
    setups, config, seed, controller : when ``setups`` is given and the diagnosis estimates
        the servo, the set-ups are flown with the base model and with the augmented model
        whose servo estimate leads the commands (:func:`tracking_before_after`).
    tracking_model : the model the tracking allocator uses (default ``model``; then the second
        flight uses the augmented model).
    data_name : the recorded data's name in the report; ``title``: the section's subject.

    Returns
    -------
    ``{"payload": the diagnosis JSON (with ``rounds``: the loop run until ``none``),
    "tracking": before/after metrics or None, "markdown": the section's text}``.
    """
    from .base import as_base_model
    from .figures import write_report
    from .iterate import final_model, iterate
    from .report import summary, to_json

    base = as_base_model(model)
    rounds = iterate(base, recorded, data_name=data_name)
    d, ba = rounds[0].diagnosis, rounds[0].before_after
    payload = to_json(d, ba, model_name=getattr(base, "name", ""), data_name=data_name)
    payload["rounds"] = [
        {
            "round": r.index,
            "verdict": r.diagnosis.verdict,
            "effects": [e.family for e in r.diagnosis.effects],
            "rmse_before": r.before_after.rmse_before["aggregate"],
            "rmse_after": r.before_after.rmse_after["aggregate"],
        }
        for r in rounds
    ]
    payload["final_verdict"] = rounds[-1].diagnosis.verdict
    out = Path(out_dir)
    write_report(d, ba, payload, out)
    augmented = final_model(rounds) if d.effects else None
    servo = None if augmented is None else augmented.servo
    tracking = None
    if setups and servo is not None:
        result = tracking_before_after(
            tracking_model if tracking_model is not None else model,
            setups,
            servo,
            config=config,
            seed=seed,
            controller=controller,
            after_model=augmented if tracking_model is None else tracking_model,
        )
        tracking = {"before": result["before"], "after": result["after"], "servo": servo.to_dict()}
    chain = "; ".join(
        f"round {r['round']}: {r['verdict']} ({r['rmse_before']:.4g} -> {r['rmse_after']:.4g})"
        for r in payload["rounds"]
    )
    lines = [
        f"## Diagnosis: {title}",
        "",
        f"The model does not declare the effect. The residual of its prediction on "
        f"{len(recorded)} recorded run(s) ({data_name}), the diagnosis (figures in "
        f"`{out.name}/`) and the held-out errors before and after:",
        "",
        "```",
        summary(payload, rules=True),
        "```",
        "",
        f"The loop, diagnosing the augmented model again until nothing material is left "
        f"(held-out RMSE, 6-D): {chain}.",
        "",
    ]
    if tracking is not None:
        b, a = tracking["before"]["overall"], tracking["after"]["overall"]
        sv = tracking["servo"]
        lines += [
            f"Tracking with the base model, then with the augmented model, whose servo "
            f"estimate (delay {1e3 * sv['delay_s']:.0f} ms, lag {1e3 * sv['lag_s']:.0f} ms) "
            f"leads the commands (`LagAwareCommander`; its A, B at a frame are the base "
            f"model's, the servo is what it adds for the controller): RMSE {b['rmse']:.4g} -> "
            f"{a['rmse']:.4g} (6-D), Fz {b['rmse_per_channel'][2]:.4g} -> "
            f"{a['rmse_per_channel'][2]:.4g} N.",
            "",
        ]
    return {"payload": payload, "tracking": tracking, "markdown": "\n".join(lines)}
