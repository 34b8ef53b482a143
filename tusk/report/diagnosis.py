"""The report's residual-diagnosis section: tracking runs with slower servos than the model was
trained with, diagnosed by :mod:`tusk.residuals`, and tracking with the lag-aware command.

The demo records Affine Sym (seed 0) tracking the 10 m/s set-ups in the campaign's tunnel with
the servos made ``SLOW_SERVOS`` times slower (``actuator_dynamics.strength``: delay, lag,
deadband and backlash multiplied, the rate limit divided), an effect its training data did not
have; ``targets`` names the target the set-ups carry (the quick demo: ``QUICK_TARGETS``).
``tusk.residuals.closing.diagnosis_section(model, recorded, out_dir, *, setups, config, seed,
controller)`` finds the residual, names the effect, adds it, diagnoses again until ``none``,
reports the errors before and after, and flies the set-ups with the base model and with the
augmented model, whose servo estimate leads the commands. If it raises, the rest of the report
is still written and the section names the error.
"""

from __future__ import annotations

from pathlib import Path

from ..controller.setup import weight_text

SLOW_SERVOS = 2.0  # x the paper's servo delay (20 ms), lag (30 ms), backlash; rate / 2
# The quick demo flies its diagnosis runs on the set-ups' own target programs: on its 10 s
# set-ups with the attitude targets (trim at the rig attitude, which moves the surfaces little)
# the lag carried 2.9 % of the residual even with servos 4 x slower (verdict none); on the
# set-ups' own targets, servos 2 x slower carry 7.2 % (18.8 % of one channel) and are found
QUICK_TARGETS = "setup"
DIAGNOSIS_SPEED_MPS = 10.0  # in distribution: the residual is the servo's, not extrapolation
DIAGNOSIS_ROUND = 100  # tunnel seeds apart from the tracking rounds'


def servo_truth(config) -> dict:
    """The servo parameters the tunnel config applies (the truth the diagnosis estimates)."""
    ad = config.actuator_dynamics
    s = ad.strength if ad.enabled else 0.0
    return {
        "strength": s,
        "delay_s": ad.delay_s * s,
        "lag_s": ad.lag_s * s,
        "rate_dps": ad.rate_dps / s if s else None,
        "deadband_deg": ad.deadband_deg * s,
        "backlash_deg": ad.backlash_deg * s,
    }


def _demote(markdown: str) -> str:
    """The diagnosis report's headings one level down, under the report's own section heading."""
    return "\n".join(
        "#" + line if line.startswith("## ") else line for line in markdown.splitlines()
    )


def _targets_text(targets: str) -> str:
    if targets == "setup":
        return (
            "the set-ups' own target programs (the quick demo: on its 10 s set-ups the "
            "attitude targets move the surfaces too little for the lag to be material)"
        )
    return "the tracking stage's targets"


def _allocator_text(controller) -> str:
    if controller.weights_rule == "coefficients":
        return "the tracking experiment's allocator (the coefficients rule)"
    w = "I" if controller.W is None else str(list(controller.W))
    return (
        f"the allocation defaults, the `fixed` weights rule (W = {w}, "
        f"l0 {weight_text(controller.l0)}, "
        f"l1 {controller.l1:g})"
    )


def diagnosis_section(
    *,
    out: Path,
    setups: list,
    model_file,
    seed: int = 0,
    controller=None,
    targets: str = "attitude",
) -> dict:
    """The section: ``markdown``, ``figures`` (PNG paths), ``results`` (JSON-ready).

    ``controller``: the controller set-up the slow-servo runs are flown with. Default the
    ``fixed`` weights rule (W = I, l0 1e-4, l1 1e-3) on the set-ups' targets as given: a user's
    runs recorded with the allocation defaults. ``targets``: what those targets are, for the
    text (``attitude`` or ``setup``, :func:`tusk.tracking.with_target`). (The ``coefficients``
    rule smooths the commands to a time constant of about 1.4 ticks; with it, the surfaces move
    too little near the servo bandwidth for the lag to carry a material share of the residual:
    2.5 %, under the 10 % rule, in the demo's setting.)"""
    from ..controller import ControllerSetup
    from ..learning import load_model
    from ..residuals.closing import diagnosis_section as section_of
    from ..runs import Campaign, write_campaign
    from ..tracking import round_seed, track_run
    from ..tracking.setups import select_setups
    from ..tunnel import TunnelConfig

    chosen = select_setups(setups, speeds_mps=[DIAGNOSIS_SPEED_MPS]) or setups[:1]
    slow = SLOW_SERVOS
    config = TunnelConfig.coerce(chosen[0].meta.get("effects")).updated(
        {"actuator_dynamics.enabled": True, "actuator_dynamics.strength": slow}
    )
    truth = servo_truth(config)
    controller = controller or ControllerSetup(weights_rule="fixed", target_rule="setup")
    try:
        model = load_model(model_file)
        recorded = [
            track_run(
                model,
                s,
                config=config,
                seed=round_seed(s, DIAGNOSIS_ROUND),
                controller=controller,
                label="affine-sym",
                name=f"{s.name}_slow_servos",
            )
            for s in chosen
        ]
        write_campaign(Campaign("slow-servos", recorded), out / "diagnosis_runs")
        section = section_of(
            model,
            recorded,
            out / "diagnosis",
            setups=chosen,
            config=config,
            seed=seed,
            controller=controller,
            data_name="slow-servos (diagnosis_runs/)",
            title=f"recorded tracking runs with servos {slow:g} x slower",
        )
    except Exception as exc:  # noqa: BLE001 - one section must not cost the whole report
        message = f"{type(exc).__name__}: {exc}"
        return {
            "markdown": f"*The diagnosis section failed:* `{message}`\n",
            "figures": [],
            "results": {"status": "failed", "error": message, "truth": truth},
        }
    figures = sorted((out / "diagnosis").glob("*.png"))
    intro = (
        f"Affine Sym (seed 0) tracks the {DIAGNOSIS_SPEED_MPS:g} m/s set-ups in the campaign's "
        f"tunnel with servos {slow:g} times slower than in its training data (the truth: "
        f"delay {1e3 * truth['delay_s']:.0f} ms, lag {1e3 * truth['lag_s']:.0f} ms, rate "
        f"{truth['rate_dps']:.0f} deg/s, backlash {truth['backlash_deg']:.1f} deg, deadband "
        f"{truth['deadband_deg']:.1f} deg), flown with {_allocator_text(controller)} on "
        f"{_targets_text(targets)}; the recorded runs are in `diagnosis_runs/`."
    )
    links = ", ".join(f"[{p.stem}](diagnosis/{p.name})" for p in figures)
    markdown = "\n".join(
        [
            intro,
            "",
            _demote(section.get("markdown", "")),
            "",
            f"Figures: {links}." if links else "",
        ]
    )
    results = {
        "status": "ok",
        "truth": truth,
        "runs": [r.name for r in recorded],
        "diagnosis": section.get("payload"),
        "tracking": section.get("tracking"),
    }
    return {"markdown": markdown, "figures": [], "results": results}
