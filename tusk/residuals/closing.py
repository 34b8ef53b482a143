"""Closing the loop with a diagnosed servo: tracking before and after the lag-aware command,
and the diagnosis section of the demo report.

- :func:`tracking_before_after`: the same tracking set-up flown twice in the virtual tunnel
  (same model, allocator, tunnel seed): once with the allocator's commands sent as they are,
  once through a :class:`~tusk.residuals.actuator.LagAwareCommander` built from the diagnosed
  servo model; tracking metrics of both.
- :func:`diagnosis_section`: the `tusk demo` report's section: recorded tracking runs with servo
  lag, their residual, the diagnosis, the effect added, the estimation errors before and after,
  and the tracking errors before and after. It returns the numbers and a markdown text; the
  demo writes them into its report.

Both need :mod:`tusk.tracking` (the closed-loop experiment) and import it when called.
"""

from __future__ import annotations

from pathlib import Path

from ..allocation.servo import ServoModel
from ..runs import Run
from .actuator import LagAwareCommander


def lag_aware_filter(actuator: ServoModel, setup: Run, settings=None) -> LagAwareCommander:
    """The command filter for :func:`tusk.tracking.track_run`: ``step(u)`` and ``reset(u)``,
    clipped to the tracking allocator's position limits."""
    from ..tracking import TrackingSettings
    from ..tracking.setups import setup_rate_hz

    settings = settings or TrackingSettings()
    return LagAwareCommander(
        actuator, 1.0 / setup_rate_hz(setup), lower=settings.lb_deg, upper=settings.ub_deg
    )


def tracking_before_after(
    model, setups: list[Run], actuator: ServoModel, *, config=None, seed: int = 0, settings=None
) -> dict:
    """Track every set-up without and with the lag-aware command.

    Parameters
    ----------
    model : the wrench model the allocator uses (as :func:`tusk.tracking.track_run` takes it).
    setups : tracking set-ups (role ``tracking``, see :mod:`tusk.tracking.setups`).
    actuator : the diagnosed servo model (:attr:`AugmentedModel.actuator`).
    config : tunnel config the runs are flown in (default: each set-up's own).
    seed : tunnel seed, the same for both (so the difference is the command alone).
    settings : the allocator (:class:`tusk.tracking.TrackingSettings`).

    Returns
    -------
    ``{"before": metrics, "after": metrics, "runs_before": [...], "runs_after": [...]}`` with
    :func:`tusk.tracking.tracking_metrics` of each.
    """
    from ..tracking import track_run, tracking_metrics

    before, after = [], []
    for setup in setups:
        before.append(track_run(model, setup, config=config, seed=seed, settings=settings))
        after.append(
            track_run(
                model,
                setup,
                config=config,
                seed=seed,
                settings=settings,
                command_filter=lag_aware_filter(actuator, setup, settings),
                name=f"{setup.name}_lag_aware",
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
    settings=None,
    tracking_model=None,
) -> dict:
    """The demo report's diagnosis section.

    Parameters
    ----------
    model : the base model (a ``tusk.learning`` model or a :class:`BaseModel`).
    recorded : recorded tracking runs flown with servo lag the model does not declare.
    out_dir : folder for the figures (``report.md`` of the diagnosis goes there too).
    setups, config, seed, settings : when ``setups`` is given and the verdict names actuator
        dynamics, the set-ups are flown again without and with the lag-aware command
        (:func:`tracking_before_after`).
    tracking_model : the model the tracking allocator uses (default ``model``).

    Returns
    -------
    ``{"payload": the diagnosis JSON, "tracking": before/after metrics or None,
    "markdown": the section's text}``.
    """
    from .augment import augmented_model, before_after
    from .base import as_base_model
    from .diagnose import diagnose
    from .figures import write_report
    from .report import summary, to_json

    base = as_base_model(model)
    d = diagnose(base, recorded)
    ba = before_after(d)
    payload = to_json(d, ba, model_name=getattr(base, "name", ""), data_name="recorded tracking")
    out = Path(out_dir)
    write_report(d, ba, payload, out)
    tracking = None
    actuator = augmented_model(d).actuator
    if setups and actuator is not None:
        result = tracking_before_after(
            tracking_model if tracking_model is not None else model,
            setups,
            actuator,
            config=config,
            seed=seed,
            settings=settings,
        )
        tracking = {
            "before": result["before"],
            "after": result["after"],
            "actuator": actuator.to_dict(),
        }
    lines = [
        "## Diagnosis: a recorded tracking run with servo lag",
        "",
        f"The model does not declare the servo dynamics of the tunnel it flew in. The "
        f"residual of its prediction on {len(recorded)} recorded tracking run(s), the "
        f"diagnosis (figures in `{out.name}/`) and the errors before and after:",
        "",
        "```",
        summary(payload),
        "```",
        "",
    ]
    if tracking is not None:
        b, a = tracking["before"]["overall"], tracking["after"]["overall"]
        lines += [
            f"Tracking with the lag-aware command built from the estimate "
            f"({actuator.to_dict()}): RMSE {b['rmse']:.4g} -> {a['rmse']:.4g} (6-D), "
            f"Fz {b['rmse_per_channel'][2]:.4g} -> {a['rmse_per_channel'][2]:.4g} N.",
            "",
        ]
    return {"payload": payload, "tracking": tracking, "markdown": "\n".join(lines)}
