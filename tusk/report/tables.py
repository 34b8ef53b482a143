"""Markdown tables of the demo report, from the numbers in results.json (mean ± std).

Table I: the models at 10 m/s with and without wing taps; Table II: the 6-D RMSE per validation
speed and its change from 10 to 14 m/s; the B table: flaperon balance and symmetry residuals;
Table III: tracking RMSE per model and speed (6-D and per channel, Fz first) with the share of
saturated ticks; Table IV: RMSSD of each control input; the probe calibration table; the claims.
"""

from __future__ import annotations

import numpy as np

from ..learning.comparison import labelled_models, scaling_note
from ..learning.specs import MODELS

CHANNELS = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
UNITS = ("N", "N", "N", "N m", "N m", "N m")
FZ_FIRST = (2, 0, 1, 3, 4, 5)
CONTROL_NAMES = ("δ_la", "δ_ra", "δ_el", "δ_ru")


def ms(stat: dict, i: int | None = None, fmt: str = ".3f") -> str:
    """``mean ± std`` of a summary entry (element ``i`` of a list entry); the mean alone when
    the entry holds a single value (one seed: no spread to show)."""
    m, s = (stat["mean"], stat["std"]) if i is None else (stat["mean"][i], stat["std"][i])
    if len(stat.get("values", (0, 0))) == 1:
        return f"{m:{fmt}}"
    return f"{m:{fmt}} ± {s:{fmt.lstrip('+')}}"


def pct(stat: dict) -> str:
    """A share's ``mean ± std`` in percent."""
    return ms({k: 100 * np.asarray(v) for k, v in stat.items()}, fmt=".0f")


def md_table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table (cells already formatted)."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def label(name: str) -> str:
    """The paper's label of a model name (``affine-sym`` -> ``Affine Sym``)."""
    return MODELS[name].label if name in MODELS else name.capitalize()


def calibration_table(stats: dict) -> str:
    """Probe errors per subset and probe: V [% rms], alpha and beta [deg rms], hold means and
    every steady sample. ``stats``: subset -> probe -> {points, samples}."""
    rows = []
    for subset, probes in stats.items():
        for probe, s in probes.items():
            p, a = s["points"], s["samples"]
            rows.append(
                [
                    subset,
                    probe,
                    f"{p['speed_rms_pct']:.2f}",
                    f"{p['alpha_rms_deg']:.3f}",
                    f"{p['beta_rms_deg']:.3f}",
                    f"{a['speed_rms_pct']:.2f}",
                    f"{a['alpha_rms_deg']:.3f}",
                    f"{a['beta_rms_deg']:.3f}",
                    str(a["n"]),
                ]
            )
    header = [
        "subset",
        "probe",
        "V rms [%] (holds)",
        "α rms [deg] (holds)",
        "β rms [deg] (holds)",
        "V rms [%] (samples)",
        "α rms [deg] (samples)",
        "β rms [deg] (samples)",
        "samples",
    ]
    return md_table(header, rows)


def estimation_table(comparison: dict, key: str = "10") -> str:
    """Table I: 6-D and per-channel RMSE at ``key`` m/s for every model."""
    rows = []
    for name, r in comparison["models"].items():
        g = r["summary"]["per_speed"].get(key)
        if g is not None:
            rows.append(
                [label(name), ms(g["rmse"]), *(ms(g["rmse_per_channel"], i) for i in FZ_FIRST)]
            )
    header = ["model", "RMSE 6-D", *(f"{CHANNELS[i]} [{UNITS[i]}]" for i in FZ_FIRST)]
    return md_table(header, rows)


def speed_table(comparison: dict) -> str:
    """Table II: 6-D RMSE per validation speed and the change from 10 to 14 m/s, with the
    dimensional ablation's rows (:mod:`tusk.learning.comparison`) and a note on both."""
    models = comparison["models"]
    speeds = list(next(iter(models.values()))["summary"]["per_speed"])
    rows = []
    for name, r in labelled_models(comparison):
        s = r["summary"]
        d = s["degradation_pct"]
        rows.append(
            [
                name,
                *(ms(s["per_speed"][v]["rmse"]) for v in speeds),
                ms(d["rmse"], fmt="+.1f") + " %" if d else "n/a",
            ]
        )
    table = md_table(["model", *(f"{v} m/s" for v in speeds), "10 -> 14 m/s"], rows)
    return table + "\n" + scaling_note(comparison) + "\n"


def b_table(comparison: dict) -> str:
    """Flaperon balance |B_Fz,la| / |B_Fz,ra| and relative symmetry residual per channel (with
    the dimensional ablation's rows)."""
    rows = []
    for name, r in labelled_models(comparison):
        b = r["summary"]["b_10"]
        if b is not None:
            rows.append(
                [
                    name,
                    ms(b["ratio_fz"], fmt=".2f"),
                    *(ms(b["symmetry_residual_rel"], i, ".2f") for i in FZ_FIRST),
                ]
            )
    header = [
        "model",
        "abs(B_Fz,la) / abs(B_Fz,ra)",
        *(f"sym. residual {CHANNELS[i]}" for i in FZ_FIRST),
    ]
    return md_table(header, rows)


def _tracking_rows(tracking: dict, stage: str | None, cells) -> list[list[str]]:
    rows = []
    for name, m in tracking["models"].items():
        for v, g in m["summary"]["per_speed"].items():
            g = g if stage is None else g["per_stage"].get(stage)
            if g is not None:
                rows.append([label(name), v, *cells(g)])
    return rows


def tracking_table(tracking: dict) -> str:
    """Table III: tracking RMSE per model and speed, both stages, per channel (Fz first), with
    the saturation share and the balance floor."""

    def cells(g):
        return [
            ms(g["rmse"]),
            *(ms(g["rmse_per_channel"], i) for i in FZ_FIRST),
            pct(g["saturated_share"]),
            ms(g["floor_rmse"]) if "floor_rmse" in g else "n/a",
        ]

    header = [
        "model",
        "V [m/s]",
        "RMSE 6-D",
        *(f"{CHANNELS[i]} [{UNITS[i]}]" for i in FZ_FIRST),
        "saturated [%]",
        "balance floor 6-D",
    ]
    return md_table(header, _tracking_rows(tracking, None, cells))


def stage_table(tracking: dict, stage: str) -> str:
    """Table III for one stage, compact: 6-D and Fz RMSE, saturation share."""

    def cells(g):
        return [ms(g["rmse"]), ms(g["rmse_per_channel"], 2), pct(g["saturated_share"])]

    header = ["model", "V [m/s]", "RMSE 6-D", "Fz [N]", "saturated [%]"]
    return md_table(header, _tracking_rows(tracking, stage, cells))


def rmssd_table(tracking: dict, *, speed: str | None = None) -> str:
    """Table IV: RMSSD of each command [deg per tick] and their mean, per model."""
    rows = []
    for name, m in tracking["models"].items():
        s = m["summary"]
        g = s["overall"] if speed is None else s["per_speed"].get(speed)
        if g is None:
            continue
        rows.append(
            [label(name), *(ms(g["rmssd_deg"], i) for i in range(4)), ms(g["rmssd_mean_deg"])]
        )
    return md_table(["model", *(f"{c} [deg]" for c in CONTROL_NAMES), "mean [deg]"], rows)


def claims_table(claims: list[dict]) -> str:
    """Claim | paper | virtual tunnel | verdict."""
    rows = [[c["claim"], c["paper"], c["tunnel"], f"**{c['verdict']}**"] for c in claims]
    return md_table(["claim of the paper", "paper", "virtual tunnel", "verdict"], rows)
