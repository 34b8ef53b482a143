"""The diagnosis as JSON, as a terminal table, and its descriptors.

JSON schema (``tusk diagnose --json``; the keys outside checks rely on are marked *):

- ``verdict``\\* : the first selected family (``actuator-dynamics``, ``sensor-dynamics``,
  ``measurement-delay``, ``control-nonlinearity``, ``unused-channel``, ``periodic``, ``drift``)
  or ``none``.
- ``effects``\\* : selected effects, most important first: ``family``\\*, ``channels``\\*,
  ``parameters``\\*, ``explained_share``\\* (held-out share of the within-run residual
  variance), ``p_value``\\*, ``class`` (``model-term``, ``measurement-artefact``,
  ``per-run-nuisance``), ``explained_share_per_channel``, ``ambiguous_with``, ``step``.
- ``rmse_before``\\*, ``rmse_after``\\* : ``aggregate``\\* (6-D, mixing N and N m),
  ``per_channel``\\* (6 numbers in wrench order), ``channels``; on held-out data.
- ``rmse_steps`` : the errors after each effect in turn.
- ``tested`` : every family of every selection step with its share, p-value, null 95 %
  quantile and whether it passed.
- ``time_alignment`` : the delay scan and the measurement-delay / actuator comparison.
- ``descriptors`` : Ljung-Box per channel (a descriptor only: the noise is coloured) and the
  share of the residual the model's own inputs explain.
- ``servo`` : the actuator-dynamics estimate as ``tusk.allocation.servo.ServoModel.to_dict()``
  (``delay_s``, ``lag_s``, ``rate_dps`` (null: no limit), ``backlash_deg``, ``source``), or
  null: what ``--servo-from DIAG.json`` reads for the controller and the MPC.
- ``rules`` : the rules that decided materiality, in words.
- ``rounds`` (``--iterate``) : one entry per round: ``round``, ``verdict``, ``effects``,
  ``rmse_before``, ``rmse_after``; the top-level keys are the first round's, ``final_verdict``
  the last round's verdict.
- ``settings``, ``data`` (``name``: the data's own name, the folder's), ``notes``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from ..runs import WRENCH
from .candidates import actuator, delay
from .diagnose import materiality_rules, p_threshold, passes


def _clean(value):
    """JSON-ready: numpy to Python, non-finite floats to None."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def ljung_box(r: np.ndarray, *, lags: int = 20) -> list[dict]:
    """Ljung-Box Q and its chi-square p-value per channel (white-noise null; a descriptor)."""
    out = []
    n = len(r)
    for c in range(r.shape[1]):
        x = r[:, c] - r[:, c].mean()
        acf = np.array([np.dot(x[:-k], x[k:]) for k in range(1, lags + 1)]) / np.dot(x, x)
        q = n * (n + 2) * np.sum(acf**2 / (n - np.arange(1, lags + 1)))
        out.append({"channel": WRENCH[c], "q": float(q), "p_value": float(stats.chi2.sf(q, lags))})
    return out


def to_json(diagnosis, before_after, *, model_name: str = "", data_name: str = "") -> dict:
    """The diagnosis as a JSON-ready mapping (schema in the module docstring)."""
    s = diagnosis.settings
    ctx = diagnosis.context
    effects = [
        {
            "family": e.family,
            "class": e.finding.klass,
            "channels": e.channels,
            "parameters": e.finding.parameters,
            "explained_share": e.finding.share,
            "p_value": e.finding.p_value,
            "explained_share_per_channel": e.finding.share_per_channel,
            "ambiguous_with": e.ambiguous_with,
            "step": e.step,
        }
        for e in diagnosis.effects
    ]
    tested = []
    for i, step in enumerate(diagnosis.steps):
        m = len(step)
        for f in sorted(step.values(), key=lambda f: -f.share):
            tested.append(
                {
                    "step": i,
                    "family": f.family,
                    "explained_share": f.share,
                    "p_value": f.p_value,
                    "statistic": f.stat,
                    "null_q95": f.null_quantile_95,
                    "passes": bool(passes(f, m, s)),
                    "threshold_p": p_threshold(f, m, s),
                    "unresolved": f.unresolved or None,
                    "line_db": f.line_db,
                }
            )
    first = diagnosis.steps[0] if diagnosis.steps else {}
    align = {}
    if delay.FAMILY in first:
        align["delay_scan"] = first[delay.FAMILY].scan
        align["measurement_delay_share"] = first[delay.FAMILY].share
    if actuator.FAMILY in first:
        align["actuator_dynamics_share"] = first[actuator.FAMILY].share
    data = diagnosis.data
    notes = list(diagnosis.notes)
    b, a = before_after.rmse_before, before_after.rmse_after
    worse = [
        c
        for c, x, y in zip(b["channels"], b["per_channel"], a["per_channel"], strict=True)
        if y > x
    ]
    if diagnosis.effects and worse:
        notes.append(
            f"adding the effects raises the held-out RMSE of {', '.join(worse)}: the "
            "model may compensate part of the effect where it was trained (through "
            "the wing taps); retraining with the effect's terms is the better fix"
        )
    servo = diagnosis.servo
    out = {
        "verdict": diagnosis.verdict,
        "effects": effects,
        "servo": None if servo is None else servo.to_dict(),
        "rules": materiality_rules(s),
        "rmse_before": before_after.rmse_before,
        "rmse_after": before_after.rmse_after,
        "rmse_steps": before_after.steps,
        "tested": tested,
        "time_alignment": align,
        "descriptors": {
            "ljung_box_before": ljung_box(ctx.remove(ctx.rs)),
            "note": "Ljung-Box rejects whiteness for coloured sensor noise even on "
            "clean data: a descriptor, not a detector",
        },
        "settings": {
            "alpha": s.alpha,
            "min_share": s.min_share,
            "n_null": s.n_null,
            "max_effects": s.max_effects,
            "nuisance": s.nuisance,
            "seed": s.seed,
            "analysis_rate_hz": s.analysis_rate_hz,
            "families": list(s.families),
        },
        "data": {
            "name": data_name,
            "runs": [r.name for r in data.runs],
            "samples": int(len(data.t)),
            "analysis_samples": int(len(ctx.rs)),
            "folds": int(ctx.design.n_folds),
            "segments": int(ctx.design.n_segments),
        },
        "model": model_name,
        "notes": notes,
    }
    return _clean(out)


def _params_text(params: dict) -> str:
    keys = {
        "delay_s": "delay {:.1f} ms",
        "lag_s": "lag {:.1f} ms",
        "rate_dps": "rate {:.0f} deg/s",
        "backlash_deg": "backlash {:.2f} deg",
        "frequency_hz": "{:.2f} Hz",
        "column": "column {}",
    }
    parts = []
    for k, fmt in keys.items():
        v = params.get(k)
        if v is None or (k == "backlash_deg" and v == 0):
            continue
        parts.append(fmt.format(v * 1000 if k in ("delay_s", "lag_s") else v))
    if "effectiveness" in params:
        eff = params["effectiveness"]
        parts.append(
            "effectiveness at 20 deg "
            + ", ".join(f"{k} {v['at_plus_20deg']:.2f}" for k, v in eff.items())
        )
    if "rate_per_s" in params:
        fz = params["rate_per_s"].get("Fz_n")
        parts.append(f"Fz {fz:.3g} N/s" if fz is not None else "")
    return "; ".join(p for p in parts if p)


def summary(payload: dict, *, rules: bool = True) -> str:
    """The terminal summary: tested families ranked by explained share, effects, errors, and
    (``rules``) the rules that decided materiality."""
    from ..plaintable import format_table

    lines = [f"verdict: {payload['verdict']}"]
    if payload.get("servo"):
        sv = payload["servo"]
        rate = "none" if sv["rate_dps"] is None else f"{sv['rate_dps']:.0f} deg/s"
        lines.append(
            f"servo estimate: delay {1000 * sv['delay_s']:.1f} ms, lag {1000 * sv['lag_s']:.1f} "
            f"ms, rate {rate}, backlash {sv['backlash_deg']:.2f} deg (JSON: servo)"
        )
    first = [t for t in payload["tested"] if t["step"] == 0]
    rows = [
        [
            t["family"],
            100 * (t["explained_share"] or 0.0),
            t["p_value"],
            "yes" if t["passes"] else "no",
        ]
        for t in first
    ]
    lines.append(format_table(["family", "held-out share %", "p", "passes"], rows, floatfmt=".3g"))
    if payload["effects"]:
        rows = [
            [
                e["family"],
                e["class"],
                100 * e["explained_share"],
                e["p_value"],
                " ".join(e["channels"]),
                _params_text(e["parameters"]),
            ]
            for e in payload["effects"]
        ]
        lines.append("")
        lines.append(
            format_table(
                ["effect", "class", "share %", "p", "channels", "estimate"], rows, floatfmt=".3g"
            )
        )
    before, after = payload["rmse_before"], payload["rmse_after"]
    rows = [
        # the change to 0.01 %: rounding noise (1e-14 %) is no change
        [name, b, a, round(100 * (a - b) / b, 2) + 0.0 if b else 0.0]
        for name, b, a in zip(
            ["aggregate", *before["channels"]],
            [before["aggregate"], *before["per_channel"]],
            [after["aggregate"], *after["per_channel"]],
            strict=True,
        )
    ]
    lines.append("")
    lines.append(
        format_table(["held-out RMSE", "before", "after", "change %"], rows, floatfmt=".4g")
    )
    if rules and payload.get("rules"):
        lines += ["", "decided by:"] + [f"  - {r}" for r in payload["rules"]]
    return "\n".join(lines)
