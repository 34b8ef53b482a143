# ruff: noqa: E402  (a notebook: each cell imports what it uses)
# %% [markdown]
# # tusk tutorial: from a campaign to a flown, diagnosed, fixed model
#
# A percent-format script: run it with `python examples/tutorial.py` (add `--quick`, or set
# `TUSK_EXAMPLES_QUICK=1`, for the fast version the test suite runs), or open it as a notebook
# (`jupytext --to notebook examples/tutorial.py`, or VS Code / Spyder cells). docs/tutorial.md
# walks through the same steps with the commands that do each from the shell.
#
# The steps: generate a campaign in the virtual tunnel; train a wrench model (it calibrates the
# probes itself); evaluate it; fly it in closed loop; fly it again in a tunnel whose servos are
# slower than in its training data and diagnose the recorded runs; fly the fix; export the model
# for the Jetson as ONNX; look at a flight.

# %%
from __future__ import annotations

import os
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

QUICK = "--quick" in sys.argv or os.environ.get("TUSK_EXAMPLES_QUICK") == "1"
OUT = Path(tempfile.mkdtemp(prefix="tusk-tutorial-"))
print(f"quick: {QUICK}; writing to {OUT}")

# %% [markdown]
# ## 1. A campaign
#
# The `paper` campaign reproduces the paper's design in the virtual tunnel: probe calibration
# grids at 8, 10 and 12 m/s, force-model training at 10 m/s, validation at 7, 9, 10 and 14 m/s
# (Stage I sweeps, Stage II holds with the gust vane), and force-tracking set-ups. A campaign
# recorded in your own tunnel is a folder of runs in the same format (`tusk import` converts
# DAQ exports, ROS bags and flight logs into it).

# %%
from tusk.runs import write_campaign
from tusk.tunnel import simulate_campaign

campaign = simulate_campaign("paper", quick=QUICK, seed=0, quiet=True)
write_campaign(campaign, OUT / "campaign")
print(f"{len(campaign)} runs:", sorted({r.role for r in campaign.runs}))

# %% [markdown]
# ## 2. Train and evaluate
#
# `fit` calibrates the five-hole probes from the calibration runs, then trains the
# control-affine network y = A(o) + B(o) u with the symmetry prior on the training runs. The
# model file carries its calibration; inference is numpy only.

# %%
from tusk.errors import TuskWarning
from tusk.learning import TrainConfig, evaluate, fit, load_model

with warnings.catch_warnings():
    warnings.simplefilter("ignore", TuskWarning)  # a few samples without a flow estimate
    config = TrainConfig(width=16, max_epochs=15, patience=5) if QUICK else None
    model = fit(campaign, "affine-sym", seed=0, quiet=True, config=config)
    model.save(OUT / "affine_sym.safetensors")
    model = load_model(OUT / "affine_sym.safetensors")
    report = evaluate(model, campaign)
for speed, group in report["per_speed"].items():
    print(f"validation at {speed} m/s: 6-D RMSE {group['rmse']:.3f} (N, N m)")

# %% [markdown]
# ## 3. Fly it
#
# The closed loop in the virtual tunnel: probes -> calibration -> model -> allocator -> servos
# (delay, lag, rate limit, backlash) -> balance. What decides a command (the allocation
# backend, the position and rate limits, the weights rule, the trim, the target rule) is one
# controller set-up, `ControllerSetup`, with a TOML file form: the default is what `tusk track`
# and `tusk onboard` fly without `--controller FILE`; the file written here is what they fly
# with `--controller controller.toml` (`tusk controller init` writes the same file, with a
# comment per key). `track_run` records the run: target, measured and predicted wrench,
# commands, allocator status, and the set-up it flew.

# %%
from tusk.controller import ControllerSetup
from tusk.tracking import track_run, tracking_metrics

controller = ControllerSetup()  # box, the reference servos, the coefficients weights
controller.to_toml(OUT / "controller.toml")
controller = ControllerSetup.from_toml(OUT / "controller.toml")
print(f"controller: {controller.describe()}")
setups = [r for r in campaign.by_role("tracking") if r.name.startswith("track_v10")]
flown = [track_run(model, s, controller=controller, seed=1) for s in setups]
print(f"tracking RMSE at 10 m/s: {tracking_metrics(flown)['overall']['rmse']:.3f} (N, N m)")

# %% [markdown]
# ## 4. Diagnose recorded runs
#
# The same set-ups, in a tunnel whose servos are twice as slow as in the training data (an
# effect the model does not declare). `diagnose` finds the residual of the model on the
# recorded runs, tests it against each family of missing effects, and names the one that
# explains it; `before_after` scores the model with the effect added on held-out data.

# %%
from tusk.residuals import augmented_model, before_after, diagnose
from tusk.tunnel import TunnelConfig

slow = TunnelConfig.coerce(setups[0].meta.get("effects")).updated(
    {"actuator_dynamics.enabled": True, "actuator_dynamics.strength": 2.0}
)
recorded = [
    track_run(model, s, controller=controller, config=slow, seed=100, name=f"{s.name}_slow")
    for s in setups
]
d = diagnose(model, recorded)
ba = before_after(d)
print(f"verdict: {d.verdict}, effects {[e.family for e in d.effects]}")
print(f"held-out RMSE {ba.rmse_before['aggregate']:.4f} -> {ba.rmse_after['aggregate']:.4f}")
augmented = augmented_model(d)
augmented.save(OUT / "augmented.safetensors")

# %% [markdown]
# ## 5. Fly the fix
#
# With a servo effect found, its estimate (delay, lag, rate) drives a lag-aware command: the
# allocator's wanted deflection is led through the servo model so the surface gets there
# sooner. The same set-ups, controller and tunnel seed, without and with it.

# %%
from tusk.residuals.closing import tracking_before_after

if augmented.servo is not None:
    print(f"servo estimate: {augmented.servo.to_dict()}")
    fix = tracking_before_after(
        model,
        setups,
        augmented.servo,
        config=slow,
        seed=101,
        controller=controller,
        after_model=augmented,
    )
    print(
        f"tracking RMSE base model / augmented model with the lag-aware command: "
        f"{fix['before']['overall']['rmse']:.4f} / {fix['after']['overall']['rmse']:.4f}"
    )
else:
    print("no servo effect found: nothing to fly")

# %% [markdown]
# ## 6. Export for the Jetson
#
# The wrench network as ONNX (normalization and dynamic-pressure scaling inside the graph),
# checked with onnxruntime against the numpy fast path on the validation observations.

# %%
try:
    from tusk.interop.onnx_ import compare, export_onnx, session
except ImportError:
    print("install tusk-control[onnx] for the export")
else:
    try:
        path = export_onnx(model, OUT / "affine_sym.onnx")
        o = np.concatenate(
            [model.observation(r, invalid="nan") for r in campaign.by_role("validation")]
        )
        check = compare(model, session(path), o[np.isfinite(o).all(axis=1)])
        print(
            f"{path.name}: max |dA| {check['A_max_rel']:.1e}, |dB| {check['B_max_rel']:.1e} of max"
        )
    except ImportError as exc:
        print(f"skipped: {exc}")

# %% [markdown]
# ## 7. Look at a flight
#
# `tusk plot` (here `plot_run`) draws the wrench against target and prediction, and each
# command against its position and rate limits (those of the controller set-up the run's
# sidecar records) with the ticks at a bound marked.

# %%
try:
    from tusk.interop.plots import plot_run

    info = plot_run(recorded[0], OUT / "slow_servos.png", channels=["wrench", "commands"])
    print(f"figure {info['path']}; limits: {info['limits']['source']}")
except ImportError as exc:
    print(f"skipped: {exc}")
