"""The augmented model is a wrench model: `tusk diagnose --iterate --augment` writes it, and
`tusk evaluate`, `tusk allocate bench`, `tusk diagnose`, `tusk track` and `tusk onboard` take
it; bad base files are refused with the file named."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from tusk import runs
from tusk.cli import main
from tusk.contract import WrenchModelContract
from tusk.learning import WrenchModel, load_model
from tusk.persist import read_header
from tusk.residuals import AugmentedModel, LinearAffineModel, ServoModel
from tusk.residuals.base import LearnedModel

from .independent_plant import effect, simulate_campaign


@pytest.fixture(scope="module")
def servo_plant(tmp_path_factory):
    """The independent plant with a servo lag the linear base model does not have, diagnosed
    with --iterate; the base model file, the augmented one, the JSON."""
    root = tmp_path_factory.mktemp("servo_plant")
    camp = simulate_campaign(effect("actuator-dynamics", seed=4), seed=4)
    runs.write_campaign(camp, root / "data")
    base = LinearAffineModel().fit(camp.by_role("training")).save(root / "base.safetensors")
    code = main(
        [
            "diagnose",
            str(base),
            str(root / "data"),
            "--iterate",
            "--augment",
            str(root / "aug.safetensors"),
            "--json",
            str(root / "diag.json"),
            "--quiet",
        ]
    )
    assert code == 0
    return root, base, root / "aug.safetensors", json.loads((root / "diag.json").read_text())


def test_iterate_ends_at_none_and_writes_the_servo_estimate(servo_plant):
    root, _, aug_path, payload = servo_plant
    assert payload["verdict"] == "actuator-dynamics"
    assert payload["final_verdict"] == "none" and len(payload["rounds"]) >= 2
    for a, b in zip(payload["rounds"][:-1], payload["rounds"][1:], strict=True):
        assert b["rmse_before"]["aggregate"] < a["rmse_before"]["aggregate"]
    servo = ServoModel.from_dict(payload["servo"])
    params = payload["effects"][0]["parameters"]
    assert servo.lag_s == pytest.approx(params["lag_s"]) and servo.source == "diagnosis"
    header = read_header(aug_path)
    assert header["servo"] == payload["servo"]
    assert header["base_model"]["path"] == "base.safetensors"
    assert len(header["base_model"]["sha256"]) == 64
    assert header["layers"][0]["data"]["name"] == "data"
    assert header["layers"][0]["terms"][0]["family"] == "actuator-dynamics"


def test_load_model_returns_the_kind_the_file_holds(servo_plant):
    _, base, aug_path, _ = servo_plant
    aug = load_model(aug_path)
    assert isinstance(aug, AugmentedModel) and isinstance(load_model(base), LinearAffineModel)
    assert isinstance(aug, WrenchModelContract)
    run = runs.read_campaign(aug_path.parent / "data").by_role("validation")[0]
    o = aug.observation(run)
    a, b = aug.affine_terms(o)
    assert a.shape == (len(run), 6) and b.shape == (len(run), 6, 4)
    np.testing.assert_allclose(
        aug.predict(o, run.matrix(runs.CONTROLS)),
        a + np.einsum("ncj,nj->nc", b, run.matrix(runs.CONTROLS)),
    )
    frame = aug.observation_frame(run.matrix(runs.PROBE_PORTS)[0], run.matrix(runs.TAPS)[0], 1.2)
    np.testing.assert_allclose(frame, o[0])
    assert len(repr(aug)) < 200


def test_evaluate_takes_it_and_its_error_is_below_the_base_models(servo_plant, tmp_path):
    root, base, aug_path, _ = servo_plant
    errors = {}
    for name, path in (("base", base), ("aug", aug_path)):
        out = tmp_path / f"{name}.json"
        assert main(["evaluate", str(path), str(root / "data"), "--json", str(out)]) == 0
        errors[name] = json.loads(out.read_text())["overall"]["rmse"]
    assert errors["aug"] < 0.9 * errors["base"]


def test_diagnose_takes_it_and_finds_its_effect_removed(servo_plant, tmp_path):
    root, _, aug_path, _ = servo_plant
    out = tmp_path / "again.json"
    assert (
        main(["diagnose", str(aug_path), str(root / "data"), "--json", str(out), "--quiet"]) == 0
    )
    again = json.loads(out.read_text())
    assert "actuator-dynamics" not in [e["family"] for e in again["effects"]]


def test_allocate_bench_takes_it(servo_plant, tmp_path):
    root, _, aug_path, _ = servo_plant
    out = tmp_path / "bench.json"
    args = ["allocate", "bench", "--model", str(aug_path), "--data", str(root / "data")]
    args += ["--problems", "30", "--backends", "box", "--quiet", "--json", str(out)]
    assert main(args) == 0
    assert json.loads(out.read_text())["results"][0]["failures"] == 0


def test_a_missing_or_changed_base_model_is_refused(servo_plant, tmp_path, capsys):
    root, _, aug_path, _ = servo_plant
    moved = tmp_path / "alone" / "aug.safetensors"
    moved.parent.mkdir()
    shutil.copy(aug_path, moved)
    assert main(["evaluate", str(moved), str(root / "data")]) == 2
    err = capsys.readouterr().err
    assert "aug.safetensors" in err and "base.safetensors" in err and "not found" in err
    other = LinearAffineModel(ridge=1e-2).fit(
        runs.read_campaign(root / "data").by_role("training")
    )
    other.save(tmp_path / "alone" / "base.safetensors")
    assert main(["evaluate", str(moved), str(root / "data")]) == 2
    err = capsys.readouterr().err
    assert "does not match the SHA-256" in err and "base.safetensors" in err


# --------------------------------------------------------------- a learned base in the tunnel
@pytest.fixture(scope="module")
def tunnel_models(tmp_path_factory):
    """A small affine-sym model trained on the quick paper campaign, and the same with a servo
    fix (hand-set estimate) as an augmented model file; the 10 m/s Stage I set-up."""
    pytest.importorskip("torch")
    import warnings

    from tusk.errors import TuskWarning
    from tusk.learning import TrainConfig, fit
    from tusk.runs import Campaign
    from tusk.tunnel import TunnelConfig
    from tusk.tunnel.campaign import paper_specs, simulate_run

    keep = [
        s
        for s in paper_specs(quick=True)
        if s.role in ("calibration", "training") or s.name == "track_v10_stage1"
    ]
    camp = Campaign("paper-small", [simulate_run(s, TunnelConfig.coerce(None), 3) for s in keep])
    root = tmp_path_factory.mktemp("tunnel_models")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TuskWarning)
        model = fit(
            camp,
            "affine-sym",
            seed=0,
            quiet=True,
            config=TrainConfig(width=16, max_epochs=10, patience=5),
        )
    base_file = model.save(root / "model.safetensors")
    servo = ServoModel(0.02, 0.04).to_dict()
    term = {"family": "actuator-dynamics", "term": {"actuator": servo}, "shared": False}
    aug = AugmentedModel(
        LearnedModel(model),
        [{**term, "coef": np.ones((6, 1))}],
        np.ones(6),
        base_path=str(base_file),
    )
    aug_file = aug.save(root / "aug.safetensors")
    setup = next(r for r in camp.runs if r.name == "track_v10_stage1")
    setup = setup.slice(slice(1, None, 2))
    setup.meta.update(sample_rate_hz=50.0, name="track_v10_stage1")
    return root, base_file, aug_file, runs.write_run(setup, root / "setup.csv")


def test_track_takes_it(tunnel_models, tmp_path):
    root, base_file, aug_file, setup = tunnel_models
    runs.write_campaign(runs.Campaign("setups", [runs.read_run(setup)]), tmp_path / "setups")
    out = tmp_path / "track.json"
    args = ["track", str(base_file), str(aug_file), "--campaign", str(tmp_path / "setups")]
    args += ["--seeds", "1", "--duration", "2", "--workers", "1", "--quiet", "--json", str(out)]
    assert main(args) == 0
    result = json.loads(out.read_text())
    assert set(result["models"]) == {"model", "aug"}
    assert np.isfinite(result["models"]["aug"]["summary"]["overall"]["rmse"]["mean"])


def test_onboard_flies_it_over_the_pty(tunnel_models, tmp_path, capsys):
    pytest.importorskip("serial")
    from tusk.io.device import PtyProcess

    root, _, aug_file, setup = tunnel_models
    server = PtyProcess.tunnel("--rate", "50", "--setup", str(setup), "--seed", "1")
    port = server.start()
    try:
        rc = main(
            [
                "onboard",
                "--port",
                port,
                "--model",
                str(aug_file),
                "--target",
                str(setup),
                "--duration",
                "1",
                "--rho",
                "1.2041",
                "--json",
                str(tmp_path / "onboard.json"),
            ]
        )
    finally:
        server.stop()
    assert rc == 0
    assert "not applied onboard: actuator-dynamics" in capsys.readouterr().err
    stats = json.loads((tmp_path / "onboard.json").read_text())["loop_stats"]
    assert stats["ticks"] > 10


def test_onboard_refuses_a_model_that_reads_a_channel_the_frame_lacks(tunnel_models, capsys):
    root, base_file, _, _ = tunnel_models
    base = load_model(base_file)  # the same network reading one more input, with zero weight
    first = "hidden.0.weight"  # the first layer (tusk.learning.nets: hidden.{i})
    weights = dict(base.weights)
    weights[first] = np.hstack([weights[first], np.zeros((weights[first].shape[0], 1))])
    norm = dict(base.norm)
    norm["o_mean"], norm["o_scale"] = (
        np.append(norm["o_mean"], 0.0),
        np.append(norm["o_scale"], 1.0),
    )
    model = WrenchModel(
        base.spec,
        weights,
        norm,
        width=base.width,
        depth=base.depth,
        u0_deg=base.u0_deg,
        scaling=base.scaling,
        calibration=base.calibration,
        info=base.info,
        extra_inputs=("motor_rpm",),
    )
    path = root / "rpm_model.safetensors"
    model.save(path)
    assert main(["onboard", "--port", "/dev/null", "--model", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "motor_rpm" in err and "frame" in err


@pytest.mark.slow
@pytest.mark.parametrize(
    "family", ["sensor-dynamics", "control-nonlinearity", "unused-channel", "periodic", "drift"]
)
def test_every_familys_fix_is_applied(family, tmp_path):
    """The augmented model's own prediction (de-lagged pressures, the fitted terms, the per-run
    fixes of the recorded wrench) lowers the error on the diagnosis runs as the held-out
    estimate said, and reads back from its file the same."""
    from tusk.residuals import augmented_model, before_after, diagnose, load_augmented
    from tusk.residuals.base import predict_run

    camp = simulate_campaign(effect(family, seed=2), seed=2)
    base = LinearAffineModel().fit(camp.by_role("training"))
    val = camp.by_role("validation")
    d = diagnose(base, val)
    assert d.verdict == family
    ba = before_after(d)
    aug = augmented_model(d)
    back = load_augmented(aug.save(tmp_path / "aug.safetensors"))

    def rmse(model) -> float:
        r = []
        for run in val:
            yhat = predict_run(model, run)
            fix = getattr(model, "corrected_wrench", None)
            r.append((run.matrix(runs.WRENCH) if fix is None else fix(run, yhat)) - yhat)
        return float(np.sqrt(np.mean(np.vstack(r) ** 2)))

    applied = rmse(aug)
    assert applied < 0.95 * rmse(base)
    assert applied < 1.05 * ba.rmse_after["aggregate"]
    assert rmse(back) == pytest.approx(applied, rel=1e-9)
