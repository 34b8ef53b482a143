"""The diagnosis report: report.md and figures (matplotlib, Agg backend).

Figures: the residual of a run before and after the effects are added; residual spectra; the
residual's autocorrelation and its cross-correlation with past commands, with 95 % bounds; the
delay scan, the actuator grid and the null distributions; RMSE before and after per channel.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy import signal

from ..errors import require
from ..runs import WRENCH

UNITS = ("N", "N", "N", "N m", "N m", "N m")
CONTROL_NAMES = ("d_la", "d_ra", "d_el", "d_ru")


def _plt():
    mpl = require("matplotlib", "plots", "the diagnosis report")
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _xcorr(a: np.ndarray, b: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """Correlation of a(t) with b(t - k) for k in ``lags`` (b leads)."""
    a = (a - a.mean()) / (a.std() + 1e-300)
    b = (b - b.mean()) / (b.std() + 1e-300)
    n = len(a)
    return np.array([np.dot(a[k:], b[: n - k]) / n for k in lags])


def _bartlett(a: np.ndarray, b: np.ndarray, n_lags: int) -> float:
    """95 % bound of a cross-correlation estimate between two coloured series (Bartlett)."""
    lags = np.arange(n_lags)
    ra, rb = _xcorr(a, a, lags), _xcorr(b, b, lags)
    var = (1 + 2 * np.sum(ra[1:] * rb[1:])) / len(a)
    return float(1.96 * np.sqrt(max(var, 1.0 / len(a))))


def fig_residuals(ba, data, path: Path, run: int = 0) -> None:
    plt = _plt()
    sl = data.run_slice(run)
    t = data.t[sl]
    fig, axes = plt.subplots(6, 1, figsize=(10, 11), sharex=True)
    for c, ax in enumerate(axes):
        ax.plot(t, ba.residual_before[sl, c], color="0.6", lw=0.8, label="before (base model)")
        ax.plot(t, ba.residual_after[sl, c], color="C0", lw=0.8, label="after (effects added)")
        ax.set_ylabel(f"{WRENCH[c].split('_')[0]} [{UNITS[c]}]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"residual y - model, run '{data.runs[run].name}' (held-out fits)")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_spectra(ba, data, path: Path, peak_hz: float | None) -> None:
    plt = _plt()
    fs = 1.0 / data.dt(0)
    fig, axes = plt.subplots(2, 3, figsize=(11, 6))
    for c, ax in enumerate(axes.ravel()):
        for label, r, color in (
            ("before", ba.residual_before, "0.5"),
            ("after", ba.residual_after, "C0"),
        ):
            ps = []
            for i in range(data.n_runs):
                x = r[data.run_slice(i), c]
                f, p = signal.welch(x - x.mean(), fs=fs, nperseg=min(len(x), int(4 * fs)))
                ps.append(p)
            ax.loglog(f[1:], np.mean(ps, axis=0)[1:], color=color, lw=0.9, label=label)
        if peak_hz:
            ax.axvline(peak_hz, color="C3", ls="--", lw=0.8, label=f"peak {peak_hz:.2f} Hz")
        ax.set_title(WRENCH[c], fontsize=9)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel(f"PSD [{UNITS[c]}$^2$/Hz]")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("residual spectra (Welch, mean over runs)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_correlation(ba, data, path: Path, max_lag_s: float = 0.3) -> None:
    plt = _plt()
    run = int(np.argmax([data.bounds[i + 1] - data.bounds[i] for i in range(data.n_runs)]))
    sl = data.run_slice(run)
    dt = data.dt(run)
    lags = np.arange(int(max_lag_s / dt) + 1)
    r = ba.residual_before[sl]
    u = data.u[sl]
    fig, axes = plt.subplots(6, 2, figsize=(11, 12), sharex=True)
    for c in range(6):
        ax = axes[c, 0]
        ax.plot(lags * dt * 1000, _xcorr(r[:, c], r[:, c], lags), color="C0", lw=1.0)
        white = 1.96 / np.sqrt(len(r))
        ax.axhspan(-white, white, color="0.8", alpha=0.6, label="white-noise 95 % bound")
        ax.set_ylabel(f"{WRENCH[c]}\nautocorr. [-]", fontsize=8)
        ax.grid(alpha=0.3)
        ax = axes[c, 1]
        for j in range(u.shape[1]):
            ax.plot(
                lags * dt * 1000, _xcorr(r[:, c], u[:, j], lags), lw=1.0, label=CONTROL_NAMES[j]
            )
        bound = max(_bartlett(r[:, c], u[:, j], len(lags)) for j in range(u.shape[1]))
        ax.axhspan(-bound, bound, color="0.8", alpha=0.6, label="95 % bound (Bartlett)")
        ax.set_ylabel("cross-corr. [-]", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[0, 1].legend(fontsize=7, ncol=3)
    axes[0, 0].set_title("residual autocorrelation (coloured noise: a descriptor)")
    axes[0, 1].set_title("residual vs past commands u(t - lag)")
    for ax in axes[-1]:
        ax.set_xlabel("lag [ms]")
    fig.suptitle(f"run '{data.runs[run].name}', base model")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_scans(diagnosis, path: Path) -> None:
    plt = _plt()
    step0 = diagnosis.steps[0] if diagnosis.steps else {}
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    ax = axes[0]
    dly = step0.get("measurement-delay")
    if dly is not None and dly.scan:
        d = np.array(dly.scan["delay_s"]) * 1000
        ax.plot(
            d,
            100 * np.array(dly.scan["held_out_share"]),
            "o-",
            ms=3,
            label="measurement-delay share",
        )
        al = dly.scan.get("sensor_alignment")
        if al:
            ax2 = ax.twinx()
            ax2.plot(
                np.array(al["delay_s"]) * 1000,
                al["r2"],
                color="C2",
                lw=1,
                label="sensors-only fit of the wrench",
            )
            ax2.set_ylabel("R$^2$ of sensors-only fit [-]", color="C2")
            ax2.legend(loc="lower right", fontsize=7)
    ax.set_xlabel("wrench compared at t + d, d [ms]")
    ax.set_ylabel("held-out share [%]")
    ax.set_title("time alignment")
    ax.legend(loc="upper left", fontsize=7)
    ax.grid(alpha=0.3)
    ax = axes[1]
    act = step0.get("actuator-dynamics")
    if act is not None and act.scan:
        grid = act.scan["grid"]
        delays = sorted(
            {g["delay_s"] for g in grid if g["rate_dps"] is None and g["backlash_deg"] == 0}
        )
        lags = sorted(
            {g["lag_s"] for g in grid if g["rate_dps"] is None and g["backlash_deg"] == 0}
        )
        img = np.full((len(lags), len(delays)), np.nan)
        for g, s in zip(grid, act.scan["held_out_share"], strict=True):
            if g["rate_dps"] is None and g["backlash_deg"] == 0:
                img[lags.index(g["lag_s"]), delays.index(g["delay_s"])] = 100 * s
        im = ax.imshow(img, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(delays)), [f"{1000 * v:.0f}" for v in delays])
        ax.set_yticks(range(len(lags)), [f"{1000 * v:.0f}" for v in lags])
        fig.colorbar(im, ax=ax, label="held-out share [%]")
    ax.set_xlabel("servo delay [ms]")
    ax.set_ylabel("servo lag [ms]")
    ax.set_title("actuator-dynamics grid")
    ax = axes[2]
    for i, (_, f) in enumerate(sorted(step0.items())):
        if len(f.null) == 0:
            continue
        null = np.asarray(f.null)
        mu, sd = null.mean(), null.std() + 1e-12
        jitter = np.random.default_rng(i).uniform(-0.2, 0.2, len(null))
        ax.scatter(
            i + jitter, (null - mu) / sd, s=2, color="0.6", label="null draws" if i == 0 else None
        )
        ax.plot([i], [(f.stat - mu) / sd], "D", color="C3", label="real" if i == 0 else None)
    ax.set_xticks(range(len(step0)), [k.replace("-", "-\n") for k in sorted(step0)], fontsize=7)
    ax.set_yscale("symlog", linthresh=3)
    ax.set_ylabel("statistic, standardized by its null [-]")
    ax.set_title("each family against its null")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig_before_after(payload: dict, path: Path) -> None:
    plt = _plt()
    before, after = payload["rmse_before"], payload["rmse_after"]
    x = np.arange(6)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), gridspec_kw={"width_ratios": [3, 3]})
    for ax, idx, unit in ((axes[0], slice(0, 3), "N"), (axes[1], slice(3, 6), "N m")):
        xs = x[idx]
        ax.bar(xs - 0.2, np.array(before["per_channel"])[idx], 0.4, label="before", color="0.6")
        ax.bar(xs + 0.2, np.array(after["per_channel"])[idx], 0.4, label="after", color="C0")
        ax.set_xticks(xs, [WRENCH[i] for i in xs])
        ax.set_ylabel(f"held-out RMSE [{unit}]")
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    fig.suptitle(
        f"RMSE before {before['aggregate']:.4g} -> after {after['aggregate']:.4g} (6-D aggregate)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _md_table(header: list[str], rows: list[list]) -> str:
    def cell(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def write_report(diagnosis, ba, payload: dict, out_dir: str | Path) -> Path:
    """Write ``out_dir/report.md`` and its figures; returns the report's path."""
    from .report import _params_text

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = diagnosis.data
    peak = next(
        (
            e.finding.parameters.get("frequency_hz")
            for e in diagnosis.effects
            if e.family == "periodic"
        ),
        None,
    )
    fig_residuals(ba, data, out / "residuals.png")
    fig_spectra(ba, data, out / "spectra.png", peak)
    fig_correlation(ba, data, out / "correlation.png")
    fig_scans(diagnosis, out / "scans.png")
    fig_before_after(payload, out / "before_after.png")
    effects = (
        _md_table(
            ["effect", "class", "held-out share", "p", "channels", "estimate", "fix"],
            [
                [
                    e["family"],
                    e["class"],
                    f"{100 * e['explained_share']:.1f} %",
                    e["p_value"],
                    ", ".join(e["channels"]),
                    _params_text(e["parameters"]),
                    e["parameters"].get("fix", ""),
                ]
                for e in payload["effects"]
            ],
        )
        if payload["effects"]
        else "No effect passes (verdict `none`)."
    )
    tested = _md_table(
        ["step", "family", "held-out share", "p", "threshold p", "passes"],
        [
            [
                t["step"],
                t["family"],
                f"{100 * (t['explained_share'] or 0):.2f} %",
                t["p_value"],
                t["threshold_p"],
                t["passes"],
            ]
            for t in payload["tested"]
        ],
    )
    b, a = payload["rmse_before"], payload["rmse_after"]
    rmse = _md_table(
        ["", "aggregate", *b["channels"]],
        [
            ["before", b["aggregate"], *b["per_channel"]],
            ["after", a["aggregate"], *a["per_channel"]],
        ],
    )
    s = payload["settings"]
    rules = "\n".join(f"- {r}" for r in payload.get("rules", []))
    text = (
        f"""# Residual diagnosis

Model: `{payload["model"]}`; data: {payload["data"]["name"]} ({len(payload["data"]["runs"])}
runs, {payload["data"]["samples"]} samples, {payload["data"]["folds"]} folds).

**Verdict: `{payload["verdict"]}`**

## Effects

{effects}

## Every test

{s["n_null"]} null draws; the rules that decided which findings are effects:

{rules}

{tested}

## Held-out RMSE before and after [N, N m]

{rmse}

![before and after](before_after.png)

## Figures

![residuals](residuals.png)

![spectra](spectra.png)

![correlation](correlation.png)

![scans](scans.png)

## Notes

"""
        + "\n".join(f"- {n}" for n in payload["notes"])
        + "\n"
    )
    path = out / "report.md"
    path.write_text(text, encoding="utf-8")
    return path
