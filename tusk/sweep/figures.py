"""A figure per swept axis: the headline numbers against that axis's values.

Each panel is one number (validation RMSE at 10 and 14 m/s, tracking RMSE when tracked); a line
per combination of the other swept axes. Over a non-seed axis the points are the mean over
seeds with the standard deviation as error bars; over the seed axis, each seed's own value.
"""

from __future__ import annotations

from pathlib import Path

from .table import GROUP_AXES, _axis_text

HEADLINE = {
    "val_rmse_10": "validation RMSE at 10 m/s",
    "val_rmse_14": "validation RMSE at 14 m/s",
    "track_rmse": "tracking RMSE",
}


def _series_label(row: dict, others: list[str]) -> str:
    return ", ".join(f"{a} {row[a]}" for a in others) or "all"


def plot_axes(result: dict, out) -> list[Path]:
    """Write ``sweep_AXIS.png`` for every swept axis of ``result``; returns the paths."""
    from ..report.figures import pyplot, save

    rows = result["groups"]
    metrics = [k for k in HEADLINE if any(k in r["numbers"] for r in rows)]
    swept = result["swept"]
    paths = []
    plt = pyplot()
    for axis in swept:
        others = [a for a in swept if a not in (axis, "seed")]
        fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.4), squeeze=False)
        for ax, metric in zip(axes[0], metrics, strict=True):
            if axis == "seed":
                for row in rows:
                    stat = row["numbers"].get(metric)
                    if stat is not None:
                        ax.plot(
                            row["seeds"],
                            stat["values"],
                            "o-",
                            label=_series_label(row, others or list(GROUP_AXES[:2])),
                        )
                ax.set_xlabel("seed")
            else:
                xs = list(dict.fromkeys(r[axis] for r in rows))
                series: dict[str, list] = {}
                for row in rows:
                    series.setdefault(_series_label(row, others), []).append(row)
                width = 0.3 / max(1, len(series) - 1)
                for j, (label, members) in enumerate(series.items()):
                    shift = (j - (len(series) - 1) / 2) * width  # side by side, not on top
                    pts = [
                        (xs.index(r[axis]), r["numbers"][metric])
                        for r in members
                        if metric in r["numbers"]
                    ]
                    if pts:
                        ax.errorbar(
                            [p[0] + shift for p in pts],
                            [p[1]["mean"] for p in pts],
                            yerr=[p[1]["std"] for p in pts],
                            marker="o",
                            linestyle="none",
                            capsize=3,
                            label=label,
                        )
                ax.set_xticks(range(len(xs)), [_axis_text(x) for x in xs], rotation=20)
                ax.set_xlabel(axis)
            ax.set_title(HEADLINE[metric], fontsize=9)
            ax.set_ylabel("RMSE 6-D [N, N m]", fontsize=8)
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=7)
        fig.suptitle(
            f"tusk sweep over {axis} (mean ± std over seeds)"
            if axis != "seed"
            else "tusk sweep: each seed",
            fontsize=10,
        )
        fig.tight_layout()
        paths.append(save(fig, Path(out) / f"sweep_{axis}.png"))
    return paths
