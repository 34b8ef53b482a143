"""Training: a campaign's training runs -> a :class:`~tusk.learning.model.WrenchModel`.

Steps: observations through the probe calibration; a split by run (held-out runs for early
stopping, never random rows); the dynamic-pressure scaling of o and y unless
``TrainConfig.scaling == "none"`` (:mod:`tusk.learning.scaling`); normalization from the
(scaled) training rows only; Adam on the mean squared
error in normalized units (each wrench channel divided by its standard deviation, so N and N m
weigh alike), plus the symmetry loss for ``affine-sym``; early stopping on the held-out runs'
error, keeping the best state.

Deterministic for a seed on the CPU with a fixed thread count (``TrainConfig.threads``); the
seed also picks the held-out runs. CUDA is used when available unless ``device="cpu"``.
"""

from __future__ import annotations

import copy
import time
import warnings

import numpy as np

from ..errors import CalibrationError, DimensionError, RunFormatError, TuskWarning, require
from ..persist import fingerprint
from ..progress import Progress
from ..runs import CONTROLS, Campaign
from .dataset import RunArrays, auto_stride, campaign_arrays, split_runs, stack
from .model import WrenchModel
from .observation import FlowCalibration
from .scaling import scale_data
from .specs import FLAPERONS, ModelSpec, TrainConfig, model_spec


def default_calibration(campaign: Campaign, *, seed: int = 0, quiet: bool = False):
    """Calibrate the probes on the campaign's calibration runs (tusk.calibration defaults)."""
    from ..calibration import calibrate_campaign

    return calibrate_campaign(campaign, seed=seed, quiet=quiet)


def normalization(o: np.ndarray, u: np.ndarray, y: np.ndarray) -> dict:
    """Feature and target scaling from training rows.

    Observations and wrench: mean and standard deviation. Controls: root mean square, not
    centred (u = 0 stays the trim), the two flaperons pooled so the symmetry loss in normalized
    units is the physical one. A constant column gets scale 1 (and a warning for a control: its
    column of B cannot be identified from the data).
    """

    def scale(x, ref):
        s = np.asarray(x, dtype=float)
        tiny = s <= 1e-9 * np.maximum(1.0, np.abs(ref))
        return np.where(tiny, 1.0, s), tiny

    o_scale, _ = scale(o.std(axis=0), o.mean(axis=0))
    rms = np.sqrt((u**2).mean(axis=0))
    rms[list(FLAPERONS)] = np.sqrt((u[:, list(FLAPERONS)] ** 2).mean())
    u_scale, dead = scale(rms, 1.0)
    for j in np.flatnonzero(dead):
        warnings.warn(
            f"control {CONTROLS[j]} is zero in every training row: its column of B is "
            "not identifiable from this data",
            TuskWarning,
            stacklevel=3,
        )
    y_scale, _ = scale(y.std(axis=0), y.mean(axis=0))
    return {
        "o_mean": o.mean(axis=0),
        "o_scale": o_scale,
        "u_scale": u_scale,
        "y_mean": y.mean(axis=0),
        "y_scale": y_scale,
    }


def _device(device: str | None, torch) -> str:
    if device is None:
        return "cuda" if torch.cuda.is_available() else "cpu"
    return device


# Training rows whose V_r is below this share of the median V_r: the scaled wrench y / V_r^2 of
# nearly still air is dominated by whatever offset the balance has left, so say so.
SLOW_SHARE = 0.3


def _scaled(o, y, where: str):
    """(o~, y~) of one set of training rows; rows without a usable V_r raise."""
    o_s, y_s, q = scale_data(o, y)
    bad = ~np.isfinite(q)
    if bad.any():
        raise CalibrationError(
            f"{where}: {int(bad.sum())} of {len(q)} rows have no usable reference speed "
            "max(V0, V1) (not finite or not positive) for the dynamic-pressure scaling; "
            'leave them out or train with scaling "none"'
        )
    vr = np.sqrt(q)
    slow = vr < SLOW_SHARE * np.median(vr)
    if slow.any():
        warnings.warn(
            f"{where}: {int(slow.sum())} of {len(q)} rows have max(V0, V1) below "
            f"{SLOW_SHARE:g} x the median ({np.median(vr):.2f} m/s); the dynamic-pressure "
            "scaling divides their wrench by V_r^2, so a load offset there weighs heavily "
            '(scaling "none" avoids that)',
            TuskWarning,
            stacklevel=4,
        )
    return o_s, y_s


def _split(runs: list[RunArrays], config: TrainConfig, seed: int, n_obs: int):
    tr, ho = split_runs(len(runs), config.holdout_fraction, seed)
    stride = auto_stride(sum(len(r.o) for r in runs), config.max_rows)
    if len(runs) == 1:  # one run: hold out its last contiguous block
        train = stack(runs, stride=stride, rows="head", fraction=config.holdout_fraction)
        hold = stack(runs, stride=stride, rows="tail", fraction=config.holdout_fraction)
    else:
        train = stack([runs[i] for i in tr], stride=stride)
        hold = stack([runs[i] for i in ho], stride=stride)
    train = (train[0][:, :n_obs], *train[1:])
    hold = (hold[0][:, :n_obs], *hold[1:])
    return train, hold, stride, [runs[i].name for i in tr], [runs[i].name for i in ho]


def _adam(
    net, train, hold, spec: ModelSpec, config: TrainConfig, *, seed: int, label: str, quiet: bool
):
    """Adam with plateau halving and early stopping on the held-out MSE; loads the best state.

    ``train`` and ``hold`` are normalized (x, v, y) tensors. Returns ((best MSE, best epoch,
    state), [(train loss, held-out MSE) per epoch], seconds).
    """
    import torch

    from .symmetry import symmetry_loss

    X, V, Y = train
    Xh, Vh, Yh = hold
    opt = torch.optim.Adam(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt, factor=0.5, patience=max(2, config.patience // 4)
    )
    gen = torch.Generator().manual_seed(seed)
    delta = torch.tensor(config.sym_delta, dtype=torch.float32, device=X.device)
    use_sym = spec.symmetry and config.sym_lambda > 0
    best, history, n = (float("inf"), -1, None), [], len(X)
    start = time.perf_counter()
    with Progress(config.max_epochs, label, quiet=quiet) as bar:
        for epoch in range(config.max_epochs):
            net.train()
            perm = torch.randperm(n, generator=gen).to(X.device)
            total = 0.0
            for i in range(0, n, config.batch_size):
                idx = perm[i : i + config.batch_size]
                y_n, B_n = net.forward_normalized(X[idx], V[idx])
                loss = torch.mean((y_n - Y[idx]) ** 2)
                if use_sym:
                    loss = loss + symmetry_loss(B_n, delta, config.sym_lambda)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(idx)
            net.eval()
            with torch.no_grad():
                held = float(torch.mean((net.forward_normalized(Xh, Vh)[0] - Yh) ** 2))
            sched.step(held)
            history.append((total / n, held))
            if held < best[0]:
                best = (held, epoch, copy.deepcopy(net.state_dict()))
            bar.update(1, f"loss {total / n:.4f}  held-out {held:.4f}  best {best[0]:.4f}")
            if epoch - best[1] >= config.patience:
                break
    net.load_state_dict(best[2])
    return best, history, time.perf_counter() - start


def fit_arrays(
    runs: list[RunArrays],
    model: str | ModelSpec = "affine-sym",
    *,
    config: TrainConfig | None = None,
    seed: int = 0,
    device: str | None = None,
    calibration: FlowCalibration | None = None,
    data_name: str = "arrays",
    quiet: bool = False,
) -> WrenchModel:
    """Train one model on runs already turned into arrays (see :func:`fit` for the options).

    ``runs[i].o`` may hold all 13 observation columns; a model without taps uses the first 6.
    With ``config.extra_inputs`` the observation is followed by those columns (as
    :func:`fit` builds it).
    """
    torch = require("torch", "torch", "training a wrench model")
    from .nets import build_net, set_normalization, weights

    spec = model if isinstance(model, ModelSpec) else model_spec(model)
    config = config or TrainConfig()
    if not runs:
        raise RunFormatError(None, "no training runs", fix="give runs of role training")
    n_obs = spec.n_obs + len(config.extra_inputs)
    if min(r.o.shape[1] for r in runs) < n_obs:
        raise DimensionError(
            f"model '{spec.name}' needs {n_obs} observation columns"
            + (
                f" (with the extra inputs {list(config.extra_inputs)})"
                if config.extra_inputs
                else ""
            )
        )
    (o, u, y), (oh, uh, yh), stride, names_tr, names_ho = _split(runs, config, seed, n_obs)
    if config.scaling == "dynamic-pressure":
        o, y = _scaled(o, y, "training rows")
        oh, yh = _scaled(oh, yh, "held-out rows")
    norm = normalization(o, u, y)
    dev = _device(device, torch)
    saved_threads = torch.get_num_threads()
    threads = config.threads or saved_threads
    torch.set_num_threads(threads)
    try:
        torch.manual_seed(seed)
        net = build_net(
            spec.structure,
            n_obs,
            width=config.width,
            depth=config.depth,
            scaling=config.scaling,
        )
        set_normalization(net, norm)
        net = net.to(dev)

        def tensors(o_, u_, y_):
            x = (o_ - norm["o_mean"]) / norm["o_scale"]
            v = u_ / norm["u_scale"]
            t = (y_ - norm["y_mean"]) / norm["y_scale"]
            return [torch.as_tensor(a, dtype=torch.float32, device=dev) for a in (x, v, t)]

        label = f"train {spec.name} (seed {seed})"
        best, history, elapsed = _adam(
            net,
            tensors(o, u, y),
            tensors(oh, uh, yh),
            spec,
            config,
            seed=seed,
            label=label,
            quiet=quiet,
        )
    finally:
        torch.set_num_threads(saved_threads)
    info = {
        "training": {
            "seed": seed,
            "config": config.to_dict(),
            "device": dev,
            "threads": threads,
            "epochs": len(history),
            "best_epoch": best[1],
            "holdout_mse_normalized": best[0],
            "train_loss": history[best[1]][0],
            "time_s": elapsed,
            "stride": stride,
            "rows_train": int(len(o)),
            "rows_holdout": int(len(oh)),
            "runs_train": names_tr,
            "runs_holdout": names_ho,
            "torch": torch.__version__,
        },
        "data": {
            "campaign": data_name,
            "n_runs": len(runs),
            "fingerprint": fingerprint(*(a for r in runs for a in (r.o, r.u, r.y))),
        },
    }
    net = net.cpu()
    return WrenchModel(
        spec,
        weights(net),
        norm,
        width=config.width,
        depth=config.depth,
        u0_deg=config.u0_deg,
        scaling=config.scaling,
        calibration=calibration,
        info=info,
        extra_inputs=config.extra_inputs,
    )


def fit(
    campaign: Campaign,
    model: str = "affine-sym",
    *,
    calibration: FlowCalibration | None = None,
    seed: int = 0,
    config: TrainConfig | None = None,
    device: str | None = None,
    quiet: bool = False,
) -> WrenchModel:
    """Train a wrench model on the campaign's ``training`` runs.

    Parameters
    ----------
    campaign : any campaign in the run format with runs of role ``training`` (the ``validation``
        runs are left for :func:`tusk.learning.evaluate`).
    model : one of :data:`tusk.learning.MODEL_NAMES`.
    calibration : the probe calibration; None calibrates from the campaign's calibration runs
        (:func:`default_calibration`). The model carries it.
    seed : seeds the initialization, the batch order and the choice of held-out runs.
    config : hyperparameters (:class:`TrainConfig`; its defaults otherwise).
    device : ``"cpu"``, ``"cuda"``, or None for CUDA when available.
    quiet : no progress display.

    Raises
    ------
    RunFormatError
        No training runs, or a needed column is missing (named in the message).
    """
    spec = model_spec(model)
    config = config or TrainConfig()
    if calibration is None:
        calibration = default_calibration(campaign, seed=seed, quiet=quiet)
    runs = campaign_arrays(
        campaign,
        calibration,
        role="training",
        taps=spec.taps,
        purpose=f"training model '{spec.name}'",
        extra_inputs=config.extra_inputs,
    )
    return fit_arrays(
        runs,
        spec,
        config=config,
        seed=seed,
        device=device,
        calibration=calibration,
        data_name=campaign.name,
        quiet=quiet,
    )
