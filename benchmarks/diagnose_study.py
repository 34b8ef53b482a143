"""Hits, false alarms and before/after errors of ``tusk diagnose`` over families x strengths x
seeds, on the independent plant (tests/independent_plant.py) or in the virtual tunnel.

For every case the data carry one effect (or none) that the model does not declare; the base
model is trained on the same kind of data (the effect is in the training runs too) and the
diagnosis runs on the validation runs. A case is a hit when the verdict names the injected
family; on clean data a false alarm is any verdict but ``none``.

- independent plant: 6 training + 6 validation runs of 16 s at 200 Hz, base model the
  least-squares LinearAffineModel on raw pressures;
- tunnel: the ``clean`` preset with one family switched on at the given strength, the paper
  campaign's schedules shortened (3 training runs of 40 s, the 8 validation runs of 20 s, at
  100 Hz), probes calibrated once on the clean calibration runs, base model ``affine-sym``
  trained with tusk.learning.

Several effects at once: ``--effects actuator-dynamics+periodic,...`` (tunnel) switches every
named family on in the same campaign; a case then hits each effect the diagnosis names, and the
table gives the held-out RMSE before, after each single fix and after all. ``--iterate`` runs
:func:`tusk.residuals.iterate.iterate` (diagnose, augment, diagnose again until ``none``) and
records every round's verdict. ``--curve`` adds the detection-limit table: the family's
first-step held-out share and p against strength.

Usage::

    python benchmarks/diagnose_study.py --plant independent --out study-independent
    python benchmarks/diagnose_study.py --plant tunnel --seeds 0,1 --out study-tunnel
    python benchmarks/diagnose_study.py --plant tunnel --effects \
        actuator-dynamics+periodic,measurement-delay+unused-channel --strengths 1 \
        --seeds 11,12 --iterate --out study-pairs

writes ``OUT/results.json`` (every case) and ``OUT/table.md`` (the summary table).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tusk.commands.executor_options import add_executor_options, executor_from_args  # noqa: E402
from tusk.effects import EFFECT_FAMILIES  # noqa: E402
from tusk.residuals import Settings  # noqa: E402
from tusk.residuals.augment import effects_before_after  # noqa: E402
from tusk.residuals.iterate import iterate  # noqa: E402

TUNNEL_FAMILIES = EFFECT_FAMILIES
PLANT_CASES = {  # plant effect -> family the verdict must name
    "actuator-dynamics": "actuator-dynamics",
    "actuator-rate": "actuator-dynamics",
    "actuator-backlash": "actuator-dynamics",
    "sensor-dynamics": "sensor-dynamics",
    "measurement-delay": "measurement-delay",
    "control-nonlinearity": "control-nonlinearity",
    "unused-channel": "unused-channel",
    "periodic": "periodic",
    "drift": "drift",
}


# ------------------------------------------------------------------------ independent plant
def plant_case(effect_name: str, strength: float, seed: int, rounds: int = 1) -> dict:
    from tests.independent_plant import effect, simulate_campaign
    from tusk.residuals import LinearAffineModel

    eff = effect(effect_name, strength, seed=seed)
    camp = simulate_campaign(eff, seed=seed)
    model = LinearAffineModel().fit(camp.by_role("training"))
    truth = dataclasses.asdict(eff)
    return _diagnose(model, camp.by_role("validation"), seed, truth, rounds)


def plant_truth(effect_name: str, truth: dict) -> dict:
    """The injected parameters in the diagnosis' terms."""
    out = {}
    if effect_name.startswith("actuator"):
        rate = truth["servo_rate_dps"]
        out = {
            "delay_s": truth["servo_delay_s"],
            "lag_s": truth["servo_lag_s"],
            "rate_dps": rate if rate is not None and np.isfinite(rate) else None,
            "backlash_deg": truth["servo_backlash_deg"],
        }
    elif effect_name == "sensor-dynamics":
        out = {"lag_s": truth["tubing_lag_s"]}
    elif effect_name == "measurement-delay":
        out = {"delay_s": truth["wrench_delay_s"]}
    elif effect_name == "control-nonlinearity":
        out = {"effectiveness_at_20deg": 1.0 - truth["softening"]}
    elif effect_name == "unused-channel":
        out = {"column": "motor_rpm"}
    elif effect_name == "periodic":
        out = {"frequency_hz": truth["periodic_hz"], "amplitude_Fz_n": truth["periodic_n"]}
    elif effect_name == "drift":
        out = {"rate_Fz_n_per_s": 0.8 * truth["drift_n_per_s"]}  # median of |U(0.6, 1)|
    return out


# ---------------------------------------------------------------------------------- tunnel
def _tunnel_specs(schedules: str = "short"):
    """Calibration specs and training + validation specs of the paper campaign: ``full`` as
    specified (8 training runs of 60 s, 8 validation runs of 40 s), ``short`` shortened."""
    from tusk.tunnel import paper_specs

    specs = paper_specs()
    cal = [s for s in specs if s.role == "calibration"]
    if schedules == "full":
        return cal, [s for s in specs if s.role in ("training", "validation")]
    train = [dataclasses.replace(s, duration_s=40.0) for s in specs if s.role == "training"][:3]
    val = [dataclasses.replace(s, duration_s=20.0) for s in specs if s.role == "validation"]
    return cal, train + val


def _calibration(cache: Path):
    from tusk.calibration import calibrate_campaign
    from tusk.learning.model import load_calibration_file
    from tusk.runs import Campaign
    from tusk.tunnel import TunnelConfig, simulate_run

    try:
        return load_calibration_file(cache)
    except Exception:  # noqa: BLE001 - any unreadable cache: calibrate again
        cal_specs, _ = _tunnel_specs()
        cfg = TunnelConfig.preset("clean")
        runs = [simulate_run(s, cfg, 0) for s in cal_specs]
        cal = calibrate_campaign(Campaign("cal", runs, {}), seed=0, quiet=True)
        cache.parent.mkdir(parents=True, exist_ok=True)
        cal.save(cache)
        return cal


def tunnel_data(family: str, strength: float, seed: int, cache: str, schedules: str = "short"):
    """The case's campaign and trained model, kept under the output folder for reruns."""
    from tusk.learning import fit, load_model
    from tusk.residuals.base import FiniteFlow
    from tusk.runs import Campaign, read_campaign, write_campaign
    from tusk.tunnel import TunnelConfig, simulate_run

    cfg = TunnelConfig.preset("clean")
    if family != "none":
        for part in family.split("+"):  # several effects at once
            cfg = cfg.with_effect(part, strength)
    root = Path(cache).parent / "cases" / f"{family}_{strength:g}_{seed}"
    if (root / "campaign.json").is_file():
        camp = read_campaign(root)
    else:
        _, specs = _tunnel_specs(schedules)
        camp = Campaign("study", [simulate_run(s, cfg, seed) for s in specs], {})
        write_campaign(camp, root)
    calibration = _calibration(Path(cache))
    try:
        model = load_model(root / "model.safetensors")
    except Exception:  # noqa: BLE001 - absent or from an older tusk: train again
        # FiniteFlow: the calibration gives no flow where a shed vortex crosses probe 0 (a few
        # samples per run in the clean preset); bridged so that training does not stop there
        model = fit(camp, "affine-sym", calibration=FiniteFlow(calibration), seed=seed, quiet=True)
        model.calibration = calibration
        model.save(root / "model.safetensors")
    model.calibration = FiniteFlow(calibration)
    return camp, model, cfg


def tunnel_case(
    family: str,
    strength: float,
    seed: int,
    cache: str,
    schedules: str = "short",
    rounds: int = 1,
) -> dict:
    camp, model, cfg = tunnel_data(family, strength, seed, cache, schedules)
    return _diagnose(model, camp.by_role("validation"), seed, cfg.to_dict(), rounds)


def tunnel_truth(family: str, cfg: dict) -> dict:
    if family == "actuator-dynamics":
        a = cfg["actuator_dynamics"]
        s = a["strength"]
        return {
            "delay_s": s * a["delay_s"],
            "lag_s": s * a["lag_s"],
            "rate_dps": a["rate_dps"] / s,
            "backlash_deg": s * a["backlash_deg"],
            "deadband_deg": s * a["deadband_deg"],
        }
    if family == "sensor-dynamics":
        sd = cfg["sensor_dynamics"]
        return {"lag_s": sd["strength"] * float(np.median(sd["probe_tau_s"]))}
    if family == "measurement-delay":
        md = cfg["measurement_delay"]
        return {"delay_s": md["strength"] * md["delay_s"]}
    if family == "control-nonlinearity":
        cn = cfg["control_nonlinearity"]
        s = cn["strength"]
        return {
            "effectiveness_at_plus_20deg": 1 + s * (cn["square"] + cn["abs_square"]),
            "effectiveness_at_minus_20deg": 1 - s * (cn["square"] - cn["abs_square"]),
        }
    if family == "unused-channel":
        return {"column": "motor_rpm"}
    if family == "periodic":
        p = cfg["periodic"]
        return {
            "frequency_hz": p["frequency_hz"],
            "amplitude_Fz_n": p["strength"] * p["amplitude"][2],
        }
    if family == "drift":
        d = cfg["drift"]
        # the rate is normal with rms rate_per_min per run: median |rate| = 0.674 rms
        return {"rate_Fz_n_per_s": 0.674 * d["strength"] * d["rate_per_min"][2] / 60}
    return {}


# ---------------------------------------------------------------------------------- common
def _diagnose(model, runs, seed: int, truth: dict, rounds: int = 1) -> dict:
    t0 = time.process_time()
    done = iterate(model, runs, settings=Settings(seed=seed), max_rounds=rounds)
    d, ba = done[0].diagnosis, done[0].before_after
    single = {  # the held-out error with each effect's fix alone
        e.family: effects_before_after(d.context, [e]).rmse_after["aggregate"] for e in d.effects
    }
    return {
        "rounds": [
            {
                "verdict": r.diagnosis.verdict,
                "effects": [e.family for e in r.diagnosis.effects],
                "rmse_before": r.before_after.rmse_before["aggregate"],
                "rmse_after": r.before_after.rmse_after["aggregate"],
            }
            for r in done
        ],
        "final_verdict": done[-1].diagnosis.verdict,
        "rmse_single_fix": single,
        "verdict": d.verdict,
        "effects": [
            {
                "family": e.family,
                "share": e.finding.share,
                "p": e.finding.p_value,
                "channels": e.channels,
                "ambiguous_with": e.ambiguous_with,
                "parameters": _json(e.finding.parameters),
            }
            for e in d.effects
        ],
        "step0": {
            f.family: {
                "share": f.share,
                "top_channel_share": f.top_channel_share,
                "p": f.p_value,
                "p_channel": f.p_channel,
                "unresolved": f.unresolved,
                "parameters": _json(f.parameters),
            }
            for f in d.steps[0].values()
        },
        "rmse_before": ba.rmse_before,
        "rmse_after": ba.rmse_after,
        "cpu_s": time.process_time() - t0,
        "truth": _json(truth),
        "notes": d.notes,
    }


def _json(value):
    return json.loads(
        json.dumps(
            value,
            default=lambda v: (
                v.tolist()
                if hasattr(v, "tolist")
                else float(v)
                if isinstance(v, np.generic)
                else str(v)
            ),
        )
    )


def estimate_vs_truth(family: str, case: dict, truth: dict) -> str:
    """A short text comparing the estimate of the right family with the truth."""
    eff = next((e for e in case["effects"] if e["family"] == family), None)
    if eff is None or not truth:
        return ""
    p = eff["parameters"]
    parts = []
    for key in ("delay_s", "lag_s"):
        if key in truth and truth[key]:
            parts.append(f"{key[:-2]} {1000 * p.get(key, 0):.0f}/{1000 * truth[key]:.0f} ms")
    if truth.get("rate_dps"):
        rate = p.get("rate_dps")
        parts.append(
            f"rate {'none' if rate is None else f'{rate:.0f}'}/{truth['rate_dps']:.0f} deg/s"
        )
    if truth.get("backlash_deg"):
        parts.append(f"backlash {p.get('backlash_deg', 0):.2f}/{truth['backlash_deg']:.2f} deg")
    if "effectiveness" in p:
        eff20 = [v["at_plus_20deg"] for v in p["effectiveness"].values()]
        effm20 = [v["at_minus_20deg"] for v in p["effectiveness"].values()]
        want = [
            truth.get(k)
            for k in (
                "effectiveness_at_20deg",
                "effectiveness_at_plus_20deg",
                "effectiveness_at_minus_20deg",
            )
        ]
        parts.append(
            f"eff(+20) median {np.median(eff20):.2f}, eff(-20) {np.median(effm20):.2f}"
            f" / truth {', '.join(f'{w:.2f}' for w in want if w is not None)}"
        )
    if "column" in truth:
        parts.append(f"column {p.get('column')}/{truth['column']}")
    if "frequency_hz" in truth:
        parts.append(f"{p.get('frequency_hz', float('nan')):.2f}/{truth['frequency_hz']:.2f} Hz")
    if "rate_Fz_n_per_s" in truth:
        est = p.get("rate_per_s", {}).get("Fz_n", float("nan"))
        parts.append(f"Fz rate {est:.3g}/{truth['rate_Fz_n_per_s']:.3g} N/s")
    return "; ".join(parts)


def table(cases: list[dict]) -> str:
    """Markdown: per (effect, strength): hits over seeds, false alarms, shares, RMSE."""
    groups: dict[tuple, list[dict]] = {}
    for c in cases:
        groups.setdefault((c["effect"], c["strength"]), []).append(c)
    lines = [
        "| effect | strength | seeds | right verdict | held-out share (mean) | "
        "RMSE before -> after (6-D, mean) | estimate / truth (first seed) | cpu s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (effect, strength), cs in sorted(groups.items()):
        want = cs[0]["expected"]
        hits = sum(c["result"]["verdict"] == want for c in cs)
        shares = [
            next((e["share"] for e in c["result"]["effects"] if e["family"] == want), float("nan"))
            for c in cs
        ]
        before = np.mean([c["result"]["rmse_before"]["aggregate"] for c in cs])
        after = np.mean([c["result"]["rmse_after"]["aggregate"] for c in cs])
        label = "false alarms" if want == "none" else "hits"
        verdicts = ", ".join(
            sorted({c["result"]["verdict"] for c in cs if c["result"]["verdict"] != want})
        )
        note = f"{hits}/{len(cs)} {label if want != 'none' else 'none'}"
        if want == "none":
            note = f"{len(cs) - hits}/{len(cs)} false alarms"
        if verdicts:
            note += f" (else: {verdicts})"
        share_txt = "-" if np.all(np.isnan(shares)) else f"{100 * np.nanmean(shares):.1f} %"
        lines.append(
            f"| {effect} | {strength:g} | {len(cs)} | {note} | {share_txt} | "
            f"{before:.4g} -> {after:.4g} | {cs[0]['estimate']} | "
            f"{np.mean([c['result']['cpu_s'] for c in cs]):.0f} |"
        )
    return "\n".join(lines)


def pair_table(cases: list[dict]) -> str:
    """Markdown: cases with several effects: hits per effect, estimates against the truth, the
    held-out RMSE before, after each single fix and after all, and the last round's verdict."""
    lines = [
        "| effects | strength | seed | named (hits) | estimate / truth | RMSE before | after "
        "each single fix | after all | --iterate rounds: verdicts | final |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in sorted(cases, key=lambda c: (c["effect"], c["strength"], c["seed"])):
        want = c["effect"].split("+")
        res = c["result"]
        named = [e["family"] for e in res["effects"]]
        hits = ", ".join(f"{w} {'yes' if w in named else 'no'}" for w in want)
        other = [n for n in named if n not in want]
        single = "; ".join(f"{k} {v:.4g}" for k, v in res["rmse_single_fix"].items()) or "-"
        rounds = " / ".join(
            f"{r['verdict']} ({'+'.join(r['effects']) or '-'})" for r in res["rounds"]
        )
        lines.append(
            f"| {c['effect']} | {c['strength']:g} | {c['seed']} | {hits}"
            f"{' (also: ' + ', '.join(other) + ')' if other else ''} | {c['estimate']} | "
            f"{res['rmse_before']['aggregate']:.4g} | {single} | "
            f"{res['rmse_after']['aggregate']:.4g} | {rounds} | {res['final_verdict']} |"
        )
    return "\n".join(lines)


def curve_table(cases: list[dict]) -> str:
    """Markdown: the detection limit: per family and strength, the family's first-step
    held-out share (aggregate and largest channel) and p-values, and whether it was named."""
    lines = [
        "| effect | strength | seed | share (aggregate) | share (top channel) | p | p (channel) "
        "| named |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in sorted(cases, key=lambda c: (c["effect"], c["strength"], c["seed"])):
        if c["effect"] == "none" or "+" in c["effect"]:
            continue
        f = c["result"]["step0"].get(c["expected"], {})
        named = c["expected"] in [e["family"] for e in c["result"]["effects"]]
        pc = f.get("p_channel")
        lines.append(
            f"| {c['effect']} | {c['strength']:g} | {c['seed']} | "
            f"{100 * f.get('share', float('nan')):.2f} % | "
            f"{100 * f.get('top_channel_share', float('nan')):.2f} % | "
            f"{f.get('p', float('nan')):.3g} | "
            f"{'-' if pc is None else f'{pc:.3g}'} | {'yes' if named else 'no'} |"
        )
    return "\n".join(lines)


def curve_figure(cases: list[dict], path: Path) -> None:
    """The detection limit as a figure: per family, the first-step held-out share (aggregate
    and largest channel) and its p-values against strength, with the thresholds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = Settings()
    singles = [c for c in cases if c["effect"] != "none" and "+" not in c["effect"]]
    fig, (ax_share, ax_p) = plt.subplots(1, 2, figsize=(10, 4))
    for family, color in zip(sorted({c["effect"] for c in singles}), "bgrcmyk", strict=False):
        cs = sorted((c for c in singles if c["effect"] == family), key=lambda c: c["strength"])
        x = [c["strength"] for c in cs]
        f = [c["result"]["step0"][family] for c in cs]
        ax_share.plot(x, [100 * v["share"] for v in f], "o-", color=color, label=f"{family}")
        ax_share.plot(
            x, [100 * v["top_channel_share"] for v in f], "s--", color=color, label="top channel"
        )
        ax_p.semilogy(x, [v["p"] for v in f], "o-", color=color, label=family)
        ax_p.semilogy(
            x, [v["p_channel"] or 1.0 for v in f], "s--", color=color, label="top channel"
        )
    ax_share.axhline(100 * s.min_share, color="k", lw=0.8, ls=":", label="materiality")
    ax_share.set(xlabel="strength (x the tunnel's default)", ylabel="held-out share [%]")
    ax_p.axhline(s.alpha / (2 * len(s.families)), color="k", lw=0.8, ls=":", label="alpha / 2m")
    ax_p.set(xlabel="strength (x the tunnel's default)", ylabel="p (300 null draws)")
    for ax in (ax_share, ax_p):
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _run(job) -> dict:
    plant, effect, strength, seed, cache, schedules, rounds = job
    if plant == "independent":
        result = plant_case(effect, strength, seed, rounds)
        expected = PLANT_CASES.get(effect, "none")
        truth = plant_truth(effect, result["truth"])
    else:
        result = tunnel_case(effect, strength, seed, cache, schedules, rounds)
        expected = effect
        truth = {p: tunnel_truth(p, result["truth"]) for p in effect.split("+")}
        if "+" not in effect:
            truth = truth[effect]
    case = {
        "plant": plant,
        "effect": effect,
        "strength": strength,
        "seed": seed,
        "expected": expected,
        "result": result,
        "truth_parameters": truth,
    }
    if "+" in expected:
        case["estimate"] = "; ".join(
            f"{p}: {estimate_vs_truth(p, result, truth[p]) or 'not named'}"
            for p in expected.split("+")
        )
    else:
        case["estimate"] = estimate_vs_truth(expected, result, truth)
    print(
        f"{plant} {effect} {strength:g} seed {seed}: verdict {result['verdict']} "
        f"({result['cpu_s']:.0f} s cpu) {case['estimate']}",
        flush=True,
    )
    return case


def tables_from(path: Path, *, curve: bool = False) -> str:
    """The tables of the cases a study has written so far (``OUT/cases.jsonl``)."""
    cases = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    singles = [c for c in cases if "+" not in c["effect"]]
    pairs = [c for c in cases if "+" in c["effect"]]
    parts = [table(singles)] if singles else []
    parts += [pair_table(pairs)] if pairs else []
    parts += [curve_table(singles)] if curve else []
    return "\n\n".join(parts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plant", choices=("independent", "tunnel"), default="independent")
    ap.add_argument("--effects", default=None, help="comma list (default: all, and none)")
    ap.add_argument("--strengths", default="0.5,1")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument(
        "--clean-seeds",
        default=None,
        help="seeds of the clean cases (default: --seeds plus three more)",
    )
    ap.add_argument(
        "--schedules",
        choices=("short", "full"),
        default="short",
        help="tunnel: the paper campaign's schedules shortened (3 training runs of "
        "40 s, validation runs of 20 s; default) or in full",
    )
    ap.add_argument(
        "--iterate", action="store_true", help="diagnose, augment and diagnose again until none"
    )
    ap.add_argument("--curve", action="store_true", help="also the detection-limit table")
    ap.add_argument("--figure", type=Path, default=None, help="--curve: write its figure here")
    ap.add_argument("--jobs", type=int, default=1)
    add_executor_options(ap)
    ap.add_argument("--out", type=Path, default=Path("study-out"))
    args = ap.parse_args(argv)
    effects = (
        args.effects.split(",")
        if args.effects
        else list(PLANT_CASES if args.plant == "independent" else TUNNEL_FAMILIES) + ["none"]
    )
    seeds = [int(s) for s in args.seeds.split(",")]
    clean = (
        [int(s) for s in args.clean_seeds.split(",")]
        if args.clean_seeds
        else seeds + [max(seeds) + 1 + i for i in range(3)]
    )
    cache = str(args.out / "calibration.safetensors")
    rounds = 4 if args.iterate else 1
    jobs = []
    for effect in effects:
        if effect == "none":
            jobs += [(args.plant, "none", 0.0, s, cache, args.schedules, rounds) for s in clean]
        else:
            jobs += [
                (args.plant, effect, float(st), s, cache, args.schedules, rounds)
                for st in args.strengths.split(",")
                for s in seeds
            ]
    args.out.mkdir(parents=True, exist_ok=True)
    if args.plant == "tunnel":
        _calibration(Path(cache))
    partial = args.out / "cases.jsonl"  # each case as it ends (a long study can be read early)
    partial.write_text("")
    cases = []
    with executor_from_args(args, args.jobs) as pool:
        for case in pool.map(_run, jobs):
            cases.append(case)
            with partial.open("a") as f:
                f.write(json.dumps(case, default=float) + "\n")
    (args.out / "results.json").write_text(json.dumps(cases, indent=1, default=float))
    singles = [c for c in cases if "+" not in c["effect"]]
    pairs = [c for c in cases if "+" in c["effect"]]
    text = table(singles) if singles else ""
    if pairs:
        text += ("\n\n" if text else "") + pair_table(pairs)
    if args.curve:
        text += "\n\n" + curve_table(singles)
        if args.figure:
            curve_figure(singles, args.figure)
    if args.iterate:
        final = [c["result"]["final_verdict"] for c in cases]
        text += (
            f"\n\n--iterate: {sum(v == 'none' for v in final)}/{len(final)} cases end at none; "
            f"rounds {[len(c['result']['rounds']) for c in cases]}"
        )
    (args.out / "table.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
