"""``report.md`` of ``tusk demo``: every table and figure, with the claims checked up front."""

from __future__ import annotations

import math
import time

from ..controller.setup import weight_text
from ..learning.comparison import IN_DISTRIBUTION_MPS
from ..learning.evaluate import speed_key
from .claims import SIZE_BAND, context_notes, estimation_claims, tracking_claims
from .tables import (
    b_table,
    calibration_table,
    claims_table,
    estimation_table,
    label,
    md_table,
    ms,
    rmssd_table,
    speed_table,
    stage_table,
    tracking_table,
)

VERDICTS = (
    f"Verdicts are computed from the per-seed differences: **holds** — the paper's sign in every "
    f"seed and a mean within the paper's range widened to [{SIZE_BAND[0]:g} x low, "
    f"{SIZE_BAND[1]:g} x high]; **holds in direction only** — the sign in every seed, not the "
    "size; **reversed** — the opposite sign in every seed; **mixed** — the sign changes between "
    "seeds. Tracking rounds pair the models on the same tunnel seeds (model seed = round)."
)


def _figure(results: dict, key: str, caption: str) -> str:
    name = results["figures"].get(key)
    return f"![{caption}]({name})\n\n*{caption}*\n" if name else ""


def _header(results: dict) -> list[str]:
    plan, t = results["plan"], results["timing_s"]
    load = results["load_average"]
    cmd = "tusk demo" + (" --quick" if plan["quick"] else "") + f" --seeds {plan['seeds']}"
    fmt_load = lambda xs: "/".join(f"{x:.1f}" for x in xs) or "n/a"  # noqa: E731
    return [
        "# tusk demo: the sensing-to-control pipeline in the virtual tunnel",
        "",
        f"Written by `{cmd}` (tusk {results['tusk_version']}) on "
        f"{time.strftime('%Y-%m-%d %H:%M')}: {plan['seeds']} seed(s), {plan['workers']} worker "
        f"process(es), campaign seed {plan['campaign_seed']}, "
        f"{'quick' if plan['quick'] else 'full'} campaign. Total time **{t['total']:.0f} s** on "
        f"{results['cpu_count']} CPU(s), load average (1/5/15 min) {fmt_load(load['start'])} at "
        f"the start and {fmt_load(load['end'])} at the end.",
        "",
        "Pipeline: generate the `paper` campaign in the virtual tunnel -> calibrate the five-hole "
        "probes in vivo -> train the five wrench models -> evaluate them -> close the loop "
        "(probes and taps -> model -> allocator -> servos -> balance) -> report. Every number "
        "below is in `results.json`; nothing is tuned toward the paper.",
        "",
    ]


def paper_claims(results: dict) -> tuple[list[dict], list[str]]:
    """Every claim of :mod:`tusk.report.claims` checked on the demo's results, and the notes
    that put them in context."""
    comparison, tracking = results["comparison"], results["tracking"]
    return (
        estimation_claims(comparison) + tracking_claims(tracking),
        context_notes(comparison, tracking),
    )


def _claims(results: dict) -> list[str]:
    notes = results.get("claim_notes", [])
    return [
        "## The paper's claims in the virtual tunnel",
        "",
        claims_table(results["claims"]),
        VERDICTS,
        "",
        "What the same numbers also show:",
        "",
        *(f"- {n}" for n in notes),
        "",
    ]


def _calibration(results: dict) -> list[str]:
    return [
        "## 1. Probe calibration (the paper's Fig. 3)",
        "",
        "Each probe's neural calibrator, fit on the steady holds of the calibration runs "
        "without gust, scored on held-out grid attitudes (`clean`) and on the runs with the "
        "gust vane active (`gust`). Probe 0 is on the right wing tip, next to the vane.",
        "",
        calibration_table(results["calibration"]),
        _figure(
            results,
            "calibration_clean",
            "Estimated vs true V, alpha, beta on held-out grid points without gust.",
        ),
        _figure(results, "calibration_gust", "The same with the gust vane active."),
    ]


def _estimation(results: dict) -> list[str]:
    comparison = results["comparison"]
    key = speed_key(IN_DISTRIBUTION_MPS)
    n = len(comparison["seeds"])
    lines = [
        "## 2. Wrench estimation",
        "",
        f"Mean ± std over {n} training seed(s), on the validation runs (never trained on). "
        "RMSE in N and N m; the 6-D aggregate mixes the two, as in the paper, so Fz dominates.",
        "",
        f"**Table I. The models at {key} m/s, with and without wing taps** (per channel, Fz "
        "first)",
        "",
        estimation_table(comparison, key),
    ]
    for pair, c in comparison["tap_reduction_pct"].items():
        lines.append(
            f"- Wing taps cut the {key} m/s 6-D RMSE by {ms(c['rmse'], fmt='.1f')} % "
            f"({pair.replace('_vs_', ' vs ')})."
        )
    lines += [
        "",
        "**Table II. 6-D RMSE per validation speed (training at 10 m/s) and its change from 10 "
        "to 14 m/s**",
        "",
        speed_table(comparison),
        _figure(results, "rmse_by_speed", "6-D estimation RMSE against tunnel speed."),
        f"**B ratios. B over the validation data at {key} m/s**: the flaperon balance "
        "abs(B_Fz,la) / abs(B_Fz,ra) (the paper: 3.8 without the prior) and the relative "
        "symmetry residual abs(B_la + s B_ra) / mean size per channel (0: a perfect mirror).",
        "",
        b_table(comparison),
        _figure(results, "b_heatmaps", "Mean B transposed per model (the paper's Fig. 5)."),
        _figure(
            results,
            "fz_estimation",
            "Fz estimation on a validation run at 14 m/s (the paper's Fig. 6, estimation).",
        ),
    ]
    return lines


def _weights_text(tracking: dict) -> str:
    w = tracking["controller"]["weights"]
    if w["rule"] != "coefficients":
        W = "identity" if w.get("W") is None else w["W"]
        l0 = weight_text(w["l0"])
        return f"W = {W}, l0 = {l0}, l1 = {w['l1']:g} (N^2/deg^2, rule `{w['rule']}`)"
    ref = tracking.get("weights_reference") or {}
    tau = ref.get("time_constant_ticks", [])
    at = tracking.get("allocator", {})
    ws = "; ".join(
        f"{v} m/s: 1/W = "
        + ", ".join("-" if x == 0 else f"{1 / x:.3g}" for x in a["weights"]["W"])
        for v, a in at.items()
    )
    spread = (
        f"; the four directions of the surfaces take {min(tau):.1f}-{max(tau):.1f} ticks"
        if tau
        else ""
    )
    return (
        "weights by the `coefficients` rule, fixed before any tracking: W weights Fz, Tx, Ty, "
        "Tz as coefficients (1/(q S), 1/(q S b), 1/(q S c), 1/(q S b) at the airspeed the "
        "probes measure each tick; at the set-up's speed) "
        "and leaves Fx and Fy unweighted (no surface sets drag; the one rudder ties side force "
        f"to yaw moment) [{ws}]; l1 = {w['kappa']:g} x the surfaces' mean squared control power "
        f"in coefficients ({ref.get('lambda0', float('nan')):.3g} per deg^2, the tunnel's B at "
        "10 m/s, alpha = beta = 0): at the mean power the command moves half-way to the "
        f"unsmoothed optimum each tick{spread}; l0 = {weight_text(w['l0_rel'])} x that power "
        "(la, ra, el, ru when one per surface)"
    )


def _target_text(mode: str) -> str:
    if mode == "attitude":
        return (
            "Target (`attitude`): Fz steps of 6 % of q S and a 0.1 Hz sinusoid of 3 % on the "
            "trim at each instant's rig attitude (the tunnel's noise-free quasi-steady wrench "
            "at zero deflection, vane parked), the other channels held at that trim: "
            "reachable by design, so the error is the model's and the gust's, not the "
            "limits'"
        )
    return (
        "Target (`setup`, the set-ups' own columns): the trim at the run's mean attitude "
        "with the vane parked, Fz steps of 6 % of q S and a 0.1 Hz sinusoid; the other "
        "channels held at that trim (in Stage I often out of reach)"
    )


def _settings_text(tracking: dict, plan: dict) -> str:
    s, track_s = tracking["controller"], plan.get("track_s")
    span = (
        "the whole set-up"
        if track_s is None
        else (f"its first {track_s:g} s (one whole cycle of the target)")
    )
    lim = s["limits"]
    bound = lambda x: "none" if x is None else f"{x:g}"  # noqa: E731
    limits = (
        "none (unbounded)"
        if lim.get("unbounded")
        else f"{bound(lim['lower_deg'])} .. {bound(lim['upper_deg'])} deg "
        f"and {bound(lim['rate_dps'])} deg/s"
    )
    a = s["allocation"]
    file = plan.get("controller_file")
    named = f" (the controller set-up `{file}`)" if file else ""
    return (
        f"One controller for every model{named}: backend `{a['backend']}`, "
        f"{_weights_text(tracking)}; limits {limits}, unstructured models linearized at the "
        f"{a['linearize']} command. {_target_text(s['target']['rule'])}. Stage I "
        "sweeps alpha, beta and the vane while the target is tracked, Stage II holds two rig "
        f"set-points with the vane active; each is tracked for {span}. The tunnel is the "
        "campaign's (servo delay, lag, rate limit and backlash, probe tubing lag on). "
        f"{tracking['rounds']} round(s) per learned model. The oracle is the tunnel's own "
        "noise-free quasi-steady A, B: what a perfect instantaneous model could do with the "
        f"same allocator ({_rounds(tracking, 'oracle')} round(s): a reference, not a contender)."
    )


def _rounds(tracking: dict, name: str) -> int:
    m = tracking["models"].get(name)
    return 0 if m is None else len(m["per_round"])


def _tracking(results: dict) -> list[str]:
    tracking = results["tracking"]
    return [
        "## 3. Force tracking in the virtual tunnel",
        "",
        _settings_text(tracking, results["plan"]),
        "",
        "**Table III. Tracking RMSE, measured - target, over both stages** (per channel, Fz "
        "first; saturated: share of ticks with a position or rate bound active, which is "
        "saturation, not failure; balance floor: RMSE of measured - true wrench, the balance's "
        "own noise)",
        "",
        tracking_table(tracking),
        "**Table III-a. Stage I only** (alpha, beta and the vane sweep while the target is "
        "tracked)",
        "",
        stage_table(tracking, "I"),
        "**Table III-b. Stage II only** (rig held at set-points, vane active)",
        "",
        stage_table(tracking, "II"),
        _figure(
            results,
            "fz_tracking",
            "Fz tracking at 14 m/s, Stage I (the paper's Fig. 6, "
            "tracking), with the flaperon commands.",
        ),
        _figure(results, "tracking_rmse", "Fz tracking RMSE against tunnel speed."),
        "**Table IV. RMSSD of each command [deg per 10 ms tick], all set-ups**",
        "",
        rmssd_table(tracking),
        "**Table IV-a. RMSSD at 14 m/s**",
        "",
        rmssd_table(tracking, speed=speed_key(14.0)),
        _figure(results, "rmssd", "RMSSD of each control input (mean ± std over rounds)."),
        _failures(tracking),
    ]


def _failures(tracking: dict) -> str:
    rows = [
        [label(n), f"{100 * m['summary']['overall']['failed_share']['mean']:.2f}"]
        for n, m in tracking["models"].items()
    ]
    return (
        "Allocation fallbacks (a safe hold instead of an allocation) per model, share of "
        "ticks in %:\n\n" + md_table(["model", "fallback [%]"], rows)
    )


def _footer(results: dict, diagnosis_md: str, mpc_md: str = "") -> list[str]:
    lines = [
        "## 4. Residual diagnosis of tracking runs with servo lag",
        "",
        diagnosis_md,
        "",
    ]
    if mpc_md:
        lines += ["## 5. MPC allocation through slow servos", "", mpc_md, ""]
    lines += [
        f"## {6 if mpc_md else 5}. Run notes",
        "",
    ]
    timing = results["timing_s"]
    lines.append(
        md_table(
            ["stage", "wall time [s]"],
            [[k, f"{v:.1f}"] for k, v in timing.items() if math.isfinite(v)],
        )
    )
    if results["notes"]:
        lines += ["Warnings raised on the way:", ""]
        lines += [f"- {n}" for n in results["notes"]]
    lines += [
        "",
        "Files: `campaign/` (the generated campaign), `models/` (every trained model, "
        "with its calibration), `tracking_runs/` (round 0's closed-loop runs, a campaign "
        "in the run format: `tusk evaluate`, `tusk diagnose` read it), `results.json` "
        "(every number), `*.png` (the figures), `diagnosis/` and `diagnosis_runs/` (the "
        "diagnosis section's report and runs).",
        "",
    ]
    return lines


def report_markdown(results: dict, diagnosis_md: str, mpc_md: str = "") -> str:
    """The whole report from the demo's results (with claims, figures and timing)."""
    lines = (
        _header(results)
        + _claims(results)
        + _calibration(results)
        + _estimation(results)
        + _tracking(results)
        + _footer(results, diagnosis_md, mpc_md)
    )
    return "\n".join(lines)
