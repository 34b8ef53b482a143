# The Python API end to end (README.md, "The Python API"; run by tests/test_api_snippet.py).
import tempfile
from pathlib import Path

from tusk.calibration import calibrate_campaign
from tusk.controller import ControllerSetup
from tusk.learning import TrainConfig, evaluate, fit, load_model
from tusk.residuals import before_after, diagnose
from tusk.runs import PROBE_PORTS, TAPS, TIME, air_density, read_campaign, write_campaign
from tusk.tracking import campaign_setups, track_run
from tusk.tunnel import simulate_campaign

work = Path(tempfile.mkdtemp(prefix="tusk-api-"))  # everything the example writes goes here
campaign = simulate_campaign("paper", seed=0, quick=True)  # the virtual tunnel
write_campaign(campaign, work / "campaign")
campaign = read_campaign(work / "campaign")  # any campaign in the run format
calibration = calibrate_campaign(campaign, seed=0)  # both probes, in vivo
model = fit(
    campaign, "affine-sym", calibration=calibration, seed=0, config=TrainConfig(max_epochs=20)
)
model.save(work / "affine_sym.safetensors")  # carries its calibration
model = load_model(work / "affine_sym.safetensors")  # numpy only, no torch
rmse = evaluate(model, campaign)["per_speed"]["10"]["rmse"]  # validation runs, 6-D RMSE

run = campaign.by_role("validation")[0]
o = model.observation(run, invalid="nan")  # (N, 13); NaN where no flow
A, B = model.affine_terms(o)  # (N, 6), (N, 6, 4): y = A + B u

setup = ControllerSetup()  # the controller: box, reference servos, coefficients rule, attitude
setup.to_toml(work / "controller.toml")  # = `tusk controller init`; from_toml reads it back
allocator = setup.replace(backend="osqp").allocator(model, speed_mps=10.0)
sol = allocator.step(o[0], y_des=A[0], dt=0.01)  # sol.u [deg], .status, .saturated

tracking_setup = campaign_setups(campaign)[0]
controller = setup.controller(model, setup.target_for(tracking_setup), speed_mps=10.0)
t_s, dt_s = float(run[TIME][0]), 0.01  # one onboard tick on the run's first sample:
pressures_pa, taps_pa = run.matrix(PROBE_PORTS)[0], run.matrix(TAPS)[0]  # (10,), (7,) [Pa]
rho_kgm3 = float(air_density(run)[0])
step = controller.step(t_s, pressures_pa, taps_pa, rho_kgm3, dt_s)  # .u_deg, .status, .y_pred
tracked = track_run(model, tracking_setup, seed=1, controller=setup)  # closed loop in the tunnel

d = diagnose(model, campaign.by_role("validation"))  # d.verdict, d.effects
rmse_before, rmse_after = before_after(d).rmse_before, before_after(d).rmse_after
