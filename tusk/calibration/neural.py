"""Neural probe calibration: an ensemble of small MLPs with classical skip terms, trained with
PyTorch gradients and evaluated in numpy.

The ensemble has one member per fold of the calibration points: member k is trained on all
points but fold k and early-stopped on fold k (cross-validation bagging); the calibration is the
members' mean. Every point is used for fitting, every member is stopped on points it did not
see, and averaging smooths what one member makes of the noise. Member m maps normalized inputs
x and the skip design phi (see :mod:`tusk.calibration.nn_design`) to the normalized outputs:

.. math::

    f_m(x)_o = W_{out}^T \\tanh(W_d \\cdots \\tanh(W_1 x + b_1) \\cdots + b_d) + b_{out}
              + \\sum_k \\phi_{k,o}(x) w_{skip,k,o} + c_o(x),

the skip coefficients starting at their least-squares values on the member's training points and
the MLP near zero. All in float64, full batch, with L-BFGS on the flattened parameters
(gradients by torch autograd). The members are stacked into batched weight arrays and
trained as one problem, which keeps the per-call overhead small.

The fitted state is a dict of numpy arrays, so inference needs no torch: :func:`forward`
evaluates a batch; :func:`stack_members` gives the members as one network, which
:func:`tusk.calibration.fastpath.nn_predict_one` (the onboard fast path) runs on one sample.
"""

from __future__ import annotations

import numpy as np

from ..errors import CalibrationError, ConfigError, require
from ..progress import Progress


def fold_masks(n: int, folds: int, seed: int, *, repeats: int = 1) -> np.ndarray:
    """(folds * repeats, n) bool: True where a point is held out for member m.

    Each repeat is a fresh random partition into ``folds`` parts.
    """
    if folds < 2:
        raise ConfigError(
            "folds", f"{folds}; give at least 2 (early stopping needs held-out points)"
        )
    if n < 2 * folds:
        raise CalibrationError(f"{n} calibration points are too few for {folds} folds")
    rng = np.random.default_rng(seed)
    held = np.zeros((folds * repeats, n), dtype=bool)
    for r in range(repeats):
        for k, part in enumerate(np.array_split(rng.permutation(n), folds)):
            held[r * folds + k, part] = True
    return held


def depth_of(params: dict[str, np.ndarray]) -> int:
    return sum(1 for k in params if k.startswith("w_hidden"))


def _hidden(params: dict[str, np.ndarray], x: np.ndarray) -> np.ndarray:
    """Last hidden layer of every member, (M, N, width)."""
    w0 = params["w_hidden0"]  # (M, n_in, width): one GEMM for all members
    m_count, n_in, width = w0.shape
    h = x @ w0.transpose(1, 0, 2).reshape(n_in, m_count * width)
    h = np.tanh(
        h.reshape(len(x), m_count, width).transpose(1, 0, 2) + params["b_hidden0"][:, None, :]
    )
    for i in range(1, depth_of(params)):
        h = np.tanh(h @ params[f"w_hidden{i}"] + params[f"b_hidden{i}"][:, None, :])
    return h


def forward(params: dict[str, np.ndarray], x, phi, offset) -> np.ndarray:
    """Every member on normalized inputs ``x`` (N, n_in), skip design ``phi`` (N, K, n_out) and
    offsets (N, n_out); returns (M, N, n_out)."""
    skip = np.einsum("nko,mko->mno", phi, params["w_skip"], optimize=True)
    return _hidden(params, x) @ params["w_out"] + params["b_out"][:, None, :] + skip + offset[None]


def ensemble_mean(params: dict[str, np.ndarray], x, phi, offset) -> np.ndarray:
    """The members' mean (N, n_out): :func:`forward` averaged over members, but cheaper, as the
    skip term is linear in its weights and is evaluated once with their mean."""
    mlp = (_hidden(params, x) @ params["w_out"]).mean(axis=0)
    w_skip = params["w_skip"].mean(axis=0)
    return mlp + params["b_out"].mean(axis=0) + np.einsum("nko,ko->no", phi, w_skip) + offset


def stack_members(params: dict[str, np.ndarray]) -> dict:
    """The ensemble folded into one wide network for single samples: the members' hidden
    layers side by side (block-diagonal weights), the output layer and the skip term averaged
    over members (both are linear), so the mean costs a few small matmuls."""
    from scipy.linalg import block_diag

    m_count = params["w_hidden0"].shape[0]
    w0 = params["w_hidden0"]
    stacked = {
        "w0": w0.transpose(1, 0, 2).reshape(w0.shape[1], -1),
        "b0": params["b_hidden0"].reshape(-1),
        "hidden": [
            (block_diag(*params[f"w_hidden{i}"]), params[f"b_hidden{i}"].reshape(-1))
            for i in range(1, depth_of(params))
        ],
        "w_out": params["w_out"].reshape(-1, params["w_out"].shape[2]) / m_count,
        "b_out": params["b_out"].mean(axis=0),
        "w_skip": params["w_skip"].mean(axis=0),
    }
    return stacked


def torch_forward(torch, params, x, phi, offset):
    """Torch twin of :func:`forward` (tensors), for training and checks."""
    h = x.unsqueeze(0)
    for i in range(depth_of(params)):
        h = torch.tanh(h @ params[f"w_hidden{i}"] + params[f"b_hidden{i}"].unsqueeze(1))
    skip = torch.einsum("nko,mko->mno", phi, params["w_skip"])
    return h @ params["w_out"] + params["b_out"].unsqueeze(1) + skip + offset.unsqueeze(0)


def _skip_init(phi, target, train) -> tuple[np.ndarray, np.ndarray]:
    """Least squares per member and output on its training points: (M, K, n_out), (M, n_out)."""
    m_count, (n, k, n_out) = train.shape[0], phi.shape
    w = np.zeros((m_count, k, n_out))
    b = np.zeros((m_count, n_out))
    for o in range(n_out):
        used = np.flatnonzero(np.any(phi[:, :, o] != 0.0, axis=0))
        design = np.column_stack([phi[:, used, o], np.ones(n)])
        for m, rows in enumerate(train):
            coef, *_ = np.linalg.lstsq(design[rows], target[rows, o], rcond=None)
            w[m, used, o], b[m, o] = coef[:-1], coef[-1]
    return w, b


def init_params(
    x, phi, target, train, *, width: int, depth: int, seed: int
) -> dict[str, np.ndarray]:
    """Initial weights: random hidden layers, output layer near zero, skip by least squares."""
    rng = np.random.default_rng(seed)
    m_count, n_in, n_out = train.shape[0], x.shape[1], phi.shape[2]
    params = {}
    for i, fan_in in enumerate([n_in] + [width] * (depth - 1)):
        params[f"w_hidden{i}"] = rng.normal(size=(m_count, fan_in, width)) / np.sqrt(fan_in)
        params[f"b_hidden{i}"] = np.zeros((m_count, width))
    params["w_out"] = 0.01 * rng.normal(size=(m_count, width, n_out)) / np.sqrt(width)
    params["w_skip"], params["b_out"] = _skip_init(phi, target, train)
    return params


def train_ensemble(
    x,
    phi,
    offset,
    y,
    held_out,
    *,
    width: int,
    depth: int,
    max_steps: int,
    inner_iter: int = 20,
    patience: int = 15,
    seed: int = 0,
    quiet: bool = True,
    label: str = "nn calibration",
) -> tuple[dict, dict]:
    """Train the stacked members on normalized data.

    Parameters
    ----------
    x : (N, n_in) normalized inputs.
    phi, offset : (N, K, n_out) skip design and (N, n_out) fixed offsets, normalized units.
    y : (N, n_out) normalized targets.
    held_out : (M, N) bool, True on each member's early-stopping points.
    width, depth : hidden layer width and count.
    max_steps : budget in steps of ``inner_iter`` L-BFGS iterations; after each step every
        member's validation loss is checked and its best weights kept.
    patience : stop after this many steps in which no member's validation loss improved.
    seed : seeds the weight initialization (a private generator: no global random state).

    Returns
    -------
    params : name -> (M, ...) float64 arrays, each member at its best validation step.
    info : ``best_step`` and ``val_rmse`` (normalized units) per member, ``steps`` run.
    """
    torch = require("torch", "torch", "the neural probe calibrator")
    threads = torch.get_num_threads()
    # the matrices are tiny: one thread is several times faster than two, more so on a busy
    # machine; the setting is restored on the way out
    torch.set_num_threads(1)
    try:
        return _train(
            torch,
            x,
            phi,
            offset,
            y,
            held_out,
            width=width,
            depth=depth,
            max_steps=max_steps,
            inner_iter=inner_iter,
            patience=patience,
            seed=seed,
            quiet=quiet,
            label=label,
        )
    finally:
        torch.set_num_threads(threads)


def lbfgs(torch, fun, theta, *, max_iter: int, history: int = 20, callback=None):
    """Minimize ``fun(theta) -> (loss, grad)`` (float64 tensors) by L-BFGS with an Armijo
    backtracking line search; ``callback(iteration, theta)`` after each iteration may return
    True to stop. Written here rather than torch.optim.LBFGS, whose first step imports
    torch._dynamo (seconds), and scipy's L-BFGS-B, whose BLAS threads crawl on a busy machine.
    """
    loss, grad = fun(theta)
    s_hist, y_hist = [], []
    for it in range(1, max_iter + 1):
        # two-loop recursion: d = -H grad
        q = grad.clone()
        alphas = []
        for s_k, y_k in zip(reversed(s_hist), reversed(y_hist), strict=True):
            a = (s_k @ q) / (y_k @ s_k)
            q -= a * y_k
            alphas.append(a)
        if s_hist:
            q *= (s_hist[-1] @ y_hist[-1]) / (y_hist[-1] @ y_hist[-1])
        for (s_k, y_k), a in zip(zip(s_hist, y_hist, strict=True), reversed(alphas), strict=True):
            q += (a - (y_k @ q) / (y_k @ s_k)) * s_k
        d = -q
        slope = grad @ d
        if not slope < 0:  # not a descent direction: restart from steepest descent
            s_hist, y_hist = [], []
            d, slope = -grad, -(grad @ grad)
        step = 1.0 if s_hist else min(1.0, 1.0 / float(grad.abs().sum()))
        for _ in range(40):
            new_theta = theta + step * d
            new_loss, new_grad = fun(new_theta)
            if new_loss <= loss + 1e-4 * step * slope:
                break
            step *= 0.5
        else:
            return theta  # no decrease along d: converged to rounding
        s_k, y_k = new_theta - theta, new_grad - grad
        if (s_k @ y_k) > 1e-12 * float(s_k.norm() * y_k.norm()):
            s_hist.append(s_k)
            y_hist.append(y_k)
            if len(s_hist) > history:
                s_hist.pop(0)
                y_hist.pop(0)
        theta, loss, grad = new_theta, new_loss, new_grad
        if callback is not None and callback(it, theta):
            break
    return theta


def _train(
    torch,
    x,
    phi,
    offset,
    y,
    held_out,
    *,
    width,
    depth,
    max_steps,
    inner_iter,
    patience,
    seed,
    quiet,
    label,
):
    start = init_params(x, phi, y - offset, ~held_out, width=width, depth=depth, seed=seed)
    names = list(start)
    shapes = [start[k].shape for k in names]
    splits = tuple(int(i) for i in np.cumsum([int(np.prod(s)) for s in shapes])[:-1])
    f64 = torch.float64
    t = {
        k: torch.as_tensor(v, dtype=f64)
        for k, v in {"x": x, "phi": phi, "offset": offset, "y": y}.items()
    }
    weights = {}
    for key, mask in (("train", ~held_out), ("val", held_out)):
        w = mask / (mask.sum(axis=1, keepdims=True) * y.shape[1])
        weights[key] = torch.as_tensor(w, dtype=f64).unsqueeze(2)

    def unflatten(theta):
        return {
            k: p.reshape(s)
            for k, p, s in zip(names, torch.tensor_split(theta, splits), shapes, strict=True)
        }

    def squared(theta):
        return (
            torch_forward(torch, unflatten(theta), t["x"], t["phi"], t["offset"]) - t["y"]
        ) ** 2

    def loss_and_grad(theta):
        with torch.enable_grad():
            theta = theta.detach().requires_grad_(True)
            loss = (squared(theta) * weights["train"]).sum()
            (grad,) = torch.autograd.grad(loss, theta)
        return float(loss.detach()), grad

    def member_val(theta):
        with torch.no_grad():
            return (squared(theta) * weights["val"]).sum(dim=(1, 2)).numpy()

    theta0 = torch.as_tensor(np.concatenate([start[k].ravel() for k in names]), dtype=f64)
    state = {
        "step": 0,
        "since": 0,
        "best": member_val(theta0),
        "best_step": np.zeros(held_out.shape[0], dtype=int),
        "snap": {k: v.copy() for k, v in start.items()},
    }
    bar = Progress(max_steps, label, quiet=quiet)

    def callback(iteration, theta):
        if iteration % inner_iter:
            return False
        state["step"] += 1
        val = member_val(theta)
        better = val < state["best"]
        if better.any():
            current = {k: p.detach().numpy() for k, p in unflatten(theta).items()}
            for k in names:
                state["snap"][k][better] = current[k][better]
            state["best"][better] = val[better]
            state["best_step"][better] = state["step"]
            state["since"] = 0
        else:
            state["since"] += 1
        bar.update(1, f"val rmse {np.sqrt(state['best'].mean()):.2e}")
        return state["since"] >= patience

    with bar, torch.no_grad():
        lbfgs(torch, loss_and_grad, theta0, max_iter=max_steps * inner_iter, callback=callback)
    info = {
        "best_step": state["best_step"].tolist(),
        "val_rmse": np.sqrt(state["best"]).tolist(),
        "steps": state["step"],
    }
    return state["snap"], info
