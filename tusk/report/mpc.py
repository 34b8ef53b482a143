"""The report's MPC section: Fz steps and fast sinusoids through slow servos, one-step vs MPC.

The paper's set-ups change their target every 5 s: the servos hardly matter there, so the
tracking table's allocator is the one-step ``box``. This section flies Affine Sym (seed 0) and
the oracle on the fast-target set-ups of :mod:`tusk.tracking.programs` through the
``slow-servo`` tunnel (20 ms delay, 60 ms lag, 100 deg/s), with the demo's controller set-up
as the one-step allocator and the same set-up with ``backend = "mpc"`` (the servo model of the
preset, a 14-step horizon on 10 ms, the target previewed from the schedule): same weights,
limits and model. It writes one table and :data:`FIGURE` (one Fz step: target, one-step, MPC,
oracle). docs/mpc.md has the paired-seed study behind it (``benchmarks/mpc_study.py``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

FIGURE = "mpc_step_response.png"
MPC_ROUND = 200  # tunnel seeds apart from the tracking rounds' and the diagnosis section's
STYLES = {
    ("affine-sym", "one-step"): "C0-",
    ("affine-sym", "mpc"): "C1-",
    ("oracle", "one-step"): "C0:",
    ("oracle", "mpc"): "C1:",
}


def controllers(controller) -> dict:
    """The one-step set-up (``controller`` as it is, ``box`` if it was ``mpc``) and its MPC."""
    from ..tracking.programs import SLOW_SERVO, SLOW_SERVO_MPC

    one = controller if controller.backend != "mpc" else controller.replace(backend="box")
    return {
        "one-step": one,
        "mpc": controller.replace(backend="mpc", mpc=SLOW_SERVO_MPC, servo=SLOW_SERVO),
    }


def fz_errors(run) -> np.ndarray:
    return run["Fz_n"] - run["target_Fz_n"]


def step_figure(runs: dict, path: Path) -> Path:
    """One Fz step of the ``steps`` set-up (t = 2.9 .. 4.05 s): ``runs`` maps (model, allocator)
    to a recorded run of it; target, one-step and MPC, learned and oracle."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6))
    drawn_target = False
    for key, style in STYLES.items():
        run = runs.get(key)
        if run is None:
            continue
        t = run["t_s"] - run["t_s"][0]
        win = (t >= 2.9) & (t < 4.05)
        if not drawn_target:
            ax.plot(t[win], run["target_Fz_n"][win], "k-", lw=2.4, alpha=0.3, label="target")
            drawn_target = True
        ax.plot(t[win], run["Fz_n"][win], style, lw=1.3, label=f"{key[0]}, {key[1]}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Fz [N]")
    ax.set_title("Fz steps through slow servos (20 ms delay, 60 ms lag, 100 deg/s), 10 m/s")
    ax.legend(fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def mpc_section(*, out: Path, model_file, controller, duration_s: float = 10.0) -> dict:
    """The section: ``markdown``, ``figures`` (PNG paths), ``results`` (JSON-ready)."""
    from ..learning import load_model
    from ..runs import TARGETS, WRENCH
    from ..tracking import round_seed, track_run
    from ..tracking.programs import SLOW_SERVO, servo_setups
    from .tables import md_table

    setups = servo_setups([10.0], duration_s=duration_s)
    model = load_model(model_file)
    flown = controllers(controller)
    results, rows, steps = {}, [], {}
    for label, source in (("affine-sym", model), ("oracle", "oracle")):
        for name, setup in flown.items():
            runs = [
                track_run(source, s, controller=setup, seed=round_seed(s, MPC_ROUND), label=label)
                for s in setups
            ]
            e = np.concatenate([r.matrix(WRENCH) - r.matrix(TARGETS) for r in runs])
            fz = float(np.sqrt(np.mean(np.concatenate([fz_errors(r) for r in runs]) ** 2)))
            six = float(np.sqrt(np.mean(e**2)))
            sat = float(np.mean(np.concatenate([r["alloc_saturated"] for r in runs])))
            results[f"{label} {name}"] = {"fz_rmse_n": fz, "rmse_6d": six, "saturated": sat}
            steps[(label, name)] = next(r for r in runs if r.meta.get("program") == "steps")
    for label in ("affine-sym", "oracle"):
        one, mpc = results[f"{label} one-step"], results[f"{label} mpc"]
        for name, r in (("one-step", one), ("mpc", mpc)):
            gain = (
                ""
                if name == "one-step"
                else f"{100 * (r['fz_rmse_n'] / one['fz_rmse_n'] - 1):+.0f} %"
            )
            rows.append(
                [
                    label,
                    name,
                    f"{r['fz_rmse_n']:.3f}",
                    gain,
                    f"{r['rmse_6d']:.3f}",
                    f"{100 * r['saturated']:.1f}",
                ]
            )
    figure = step_figure(steps, Path(out) / FIGURE)
    md = "\n".join(
        [
            "Fast targets through slow servos (the `slow-servo` tunnel preset: "
            f"{1000 * SLOW_SERVO.delay_s:.0f} ms delay, {1000 * SLOW_SERVO.lag_s:.0f} ms lag, "
            f"{SLOW_SERVO.rate_dps:g} deg/s): Fz steps every 0.5 s and 0.5-2 Hz sinusoids at "
            f"10 m/s, {duration_s:g} s each, one tunnel seed. Same model, weights and limits; "
            "the MPC plans 14 x 10 ms through the servo model with the target previewed "
            "(docs/mpc.md has the paired-seed study).",
            "",
            md_table(
                [
                    "model",
                    "allocator",
                    "Fz RMSE [N]",
                    "change vs one-step",
                    "6-D RMSE",
                    "saturated [%]",
                ],
                rows,
            ),
            "",
            f"![one Fz step: target, one-step, MPC, oracle]({FIGURE})",
            "",
        ]
    )
    return {"markdown": md, "figures": [figure], "results": results}


def mpc_section_or_note(**kwargs) -> dict:
    """:func:`mpc_section`, or (no CasADi, or an error) a section that says why it is missing,
    so that the rest of the report is still written."""
    try:
        return mpc_section(**kwargs)
    except Exception as exc:  # noqa: BLE001 - the demo's other sections must not be lost
        text = f"*This section could not be made:* {type(exc).__name__}: {exc}\n"
        return {
            "markdown": text,
            "figures": [],
            "results": {"status": "failed", "error": str(exc)},
        }
