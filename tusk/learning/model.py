"""A trained wrench model as the rest of tusk uses it: numpy in, numpy out, no torch needed.

:class:`WrenchModel` holds the weights, the normalization, the probe calibration it was trained
with and what it was trained on; :func:`load_model` reads it back from the file
:meth:`WrenchModel.save` writes (safetensors plus a JSON header, via :mod:`tusk.persist`;
never a pickle). The calibration travels inside the model file, so evaluation and the onboard
loop need nothing else.
"""

from __future__ import annotations

import functools
import importlib
import tempfile
import warnings
from pathlib import Path

import numpy as np

from ..contract import FlowCalibration, measured_speed_mps
from ..errors import ConfigError, DimensionError, ModelFileError, TuskWarning
from ..persist import load_arrays, save_arrays
from ..runs import CONTROLS, WRENCH, Run
from .fastpath import FastWrench
from .filecheck import check_header, check_model_file
from .observation import _flow, missing_frame_channel, observation, observation_frame
from .specs import N_FLOW, N_OBS, N_U, ModelSpec, check_scaling, model_spec

MODEL_KIND = "tusk.wrench-model"
# 2: the header's "scaling" says the parameterization (version 1 files have none and are
# dimensional, "none"); a reader of version 1 only would misread a scaled model, so it refuses.
FORMAT_VERSION = 2
READ_VERSIONS = (1, 2)
_CAL_PREFIX = "calibration::"
_NORM_KEYS = ("o_mean", "o_scale", "u_scale", "y_mean", "y_scale")
# Loader of an embedded calibration by its file kind; anything else goes to tusk.calibration.
CALIBRATION_LOADERS = {
    "tusk.synthetic-probe-calibration": "tusk.learning.synthetic:load_linear_calibration"
}
_DEFAULT_CAL_LOADER = "tusk.calibration:load_calibration"
# Loader of a model file by its kind, other than this module's own (imported when asked for:
# the residual loop sits above tusk.learning)
MODEL_LOADERS = {
    "tusk-augmented-model": "tusk.residuals.augmented:load_augmented",
    "tusk-linear-affine-model": "tusk.residuals.linear:LinearAffineModel.load",
}


class WrenchModel:
    """A trained wrench model.

    Parameters
    ----------
    spec : what the model is (name, structure, wing taps, prior).
    weights : the network's weights as numpy arrays (names of :mod:`tusk.learning.nets`).
    norm : normalization arrays ``o_mean, o_scale`` (n_obs,), ``u_scale`` (4,),
        ``y_mean, y_scale`` (6,) in physical units.
    width, depth : the network's size.
    u0_deg : linearization point of the unstructured models [deg] (ignored by affine ones).
    scaling : the parameterization the weights and ``norm`` are in
        (:mod:`tusk.learning.scaling`): ``"dynamic-pressure"`` (what training gives by default)
        or ``"none"`` (dimensional, the paper's; the default here, as for files without it).
    calibration : the probe calibration the observations come from (or None).
    info : what it was trained on and how (stored in the file header).
    extra_inputs : run columns the observation carries after the taps (``tusk train --inputs
        +COLUMN``), as recorded; in the dynamic-pressure scaling they are divided by V_r^2 as
        the taps are.
    """

    def __init__(
        self,
        spec: ModelSpec,
        weights: dict,
        norm: dict,
        *,
        width: int,
        depth: int,
        u0_deg=(0.0,) * N_U,
        scaling: str = "none",
        calibration: FlowCalibration | None = None,
        info: dict | None = None,
        extra_inputs: tuple[str, ...] = (),
    ) -> None:
        self.spec = spec
        self.extra_inputs = tuple(str(c) for c in extra_inputs)
        self.scaling = check_scaling(scaling)
        self.weights = {k: np.asarray(v) for k, v in weights.items()}
        self.norm = {k: np.asarray(norm[k], dtype=float) for k in _NORM_KEYS}
        self.width, self.depth = int(width), int(depth)
        self.u0_deg = np.array(u0_deg, dtype=float)
        self.calibration = calibration
        self.info = dict(info or {})
        self.fast = FastWrench(
            spec.structure, self.weights, self.norm, self.u0_deg, scaling=self.scaling
        )

    name = property(lambda self: self.spec.name)
    taps = property(lambda self: self.spec.taps)
    n_obs = property(lambda self: self.spec.n_obs + len(self.extra_inputs))
    obs_names = property(lambda self: self.spec.obs_names + self.extra_inputs)
    affine = property(lambda self: self.spec.structure == "affine")

    def __repr__(self) -> str:
        return (
            f"WrenchModel({self.name!r}, width={self.width}, depth={self.depth}, "
            f"scaling={self.scaling!r})"
        )

    # -- inference ---------------------------------------------------------------------
    def _obs(self, o) -> np.ndarray:
        o = np.asarray(o, dtype=float)
        n = o.shape[-1] if o.ndim in (1, 2) else -1
        if n == self.n_obs:
            return o
        if n == N_OBS + len(self.extra_inputs) and not self.taps:
            # a full observation given to a model without taps
            return np.concatenate([o[..., :N_FLOW], o[..., N_OBS:]], axis=-1)
        raise DimensionError(
            f"model '{self.name}' takes observations of shape (N, {self.n_obs})"
            f"{' or (N, 13)' if not self.taps else ''}, got {o.shape}"
        )

    def affine_terms(self, o, u0=None) -> tuple[np.ndarray, np.ndarray]:
        """A (6,) [N, N m] and B (6, 4) [N/deg, N m/deg] for one observation, or (N, 6) and
        (N, 6, 4) for a batch, such that y = A + B u.

        Exact for affine models; for unstructured models the linearization at ``u0`` (default
        :attr:`u0_deg`, zero unless set at training): B = dF/du (o, u0), A = F(o, u0) - B u0.
        With dynamic-pressure scaling both include the factor V_r^2; an observation without a
        usable V_r (not finite or not positive) gives NaN.
        """
        return self.fast.affine_terms(self._obs(o), u0)

    def predict(self, o, u) -> np.ndarray:
        """The wrench y (N, 6) [N, N m] (or (6,)) for observations o and controls u [deg]."""
        o = self._obs(o)
        u = np.asarray(u, dtype=float)
        if u.shape[-1] != N_U or u.ndim != o.ndim or (o.ndim == 2 and len(u) != len(o)):
            raise DimensionError(
                f"u must have shape {(len(o), N_U) if o.ndim == 2 else (N_U,)} "
                f"to match o {o.shape}, got {u.shape}"
            )
        return self.fast.predict(o, u)

    def observation(
        self, run: Run, calibration: FlowCalibration | None = None, *, invalid: str = "raise"
    ) -> np.ndarray:
        """The observation of every sample of ``run`` for this model (its own calibration unless
        one is given; ``invalid`` as :func:`tusk.learning.observation`)."""
        return observation(
            run,
            calibration or self.calibration,
            taps=self.taps,
            invalid=invalid,
            extra=self.extra_inputs,
        )

    def observation_frame(self, pressures_pa, taps_pa, rho_kgm3: float, extra=None) -> np.ndarray:
        """One onboard frame (probe pressures (10,) [Pa], taps (7,) [Pa], density) -> o.

        ``extra``: {column: value} of the frame's channels beyond the probes and taps; a model
        with ``extra_inputs`` raises :class:`~tusk.errors.ConfigError` for one it lacks."""
        o = observation_frame(pressures_pa, taps_pa, rho_kgm3, self.calibration, taps=self.taps)
        if not self.extra_inputs:
            return o
        missing = [c for c in self.extra_inputs if extra is None or c not in extra]
        if missing:
            raise missing_frame_channel(self.name, missing[0])
        return np.concatenate([o, [float(extra[c]) for c in self.extra_inputs]])

    def flow(self, pressures_pa, rho_kgm3) -> np.ndarray:
        """The flow (N, 6) of the calibrated probes, as :meth:`FlowCalibration.flow`."""
        p = np.atleast_2d(np.asarray(pressures_pa, dtype=float))
        rho = np.broadcast_to(np.asarray(rho_kgm3, dtype=float), (len(p),))
        return _flow(self.calibration, p, rho, f"model '{self.name}'", invalid="nan")

    def airspeed_mps(self, o) -> float:
        """The airspeed [m/s] measured in o: the mean of the two probes' V (NaN without flow)."""
        return measured_speed_mps(o)

    def predict_run(self, run: Run) -> np.ndarray:
        """The wrench (N, 6) [N, N m] predicted along ``run`` (its observations and controls)."""
        return self.predict(self.observation(run), run.matrix(CONTROLS))

    def to_torch(self, dtype=None):
        """The torch network with these weights, normalization and scaling: its ``forward`` and
        ``affine_terms`` compute what :meth:`predict` and :meth:`affine_terms` do (for tests,
        gradients and fine-tuning)."""
        import torch

        from .nets import build_net, set_normalization

        net = build_net(
            self.spec.structure,
            self.n_obs,
            width=self.width,
            depth=self.depth,
            scaling=self.scaling,
        )
        net.load_state_dict({k: torch.as_tensor(v) for k, v in self.weights.items()})
        net = net.to(dtype or torch.float32)
        set_normalization(net, self.norm)
        return net.eval()

    # -- persistence -------------------------------------------------------------------
    def header(self) -> dict:
        return {
            "format_version": FORMAT_VERSION,
            "model": self.name,
            "structure": self.spec.structure,
            "taps": self.taps,
            "symmetry": self.spec.symmetry,
            "observation": list(self.obs_names),
            "controls": list(CONTROLS),
            "wrench": list(WRENCH),
            "architecture": {"width": self.width, "depth": self.depth, "activation": "tanh"},
            "scaling": self.scaling,
            "normalization": {k: v.tolist() for k, v in self.norm.items()},
            "u0_deg": self.u0_deg.tolist(),
            "extra_inputs": list(self.extra_inputs),
            **self.info,
        }

    def save(self, path: str | Path) -> Path:
        """Write the model (and its calibration) to one safetensors file."""
        arrays = dict(self.weights)
        header = self.header()
        header["calibration"] = None
        if self.calibration is not None:
            cal = _calibration_payload(self.calibration)
            if cal is not None:
                cal_arrays, header["calibration"] = cal
                arrays.update({_CAL_PREFIX + k: v for k, v in cal_arrays.items()})
        return save_arrays(path, arrays, header, kind=MODEL_KIND)


def _read_any(path: Path) -> tuple[dict, dict]:
    """Arrays and header of a tusk.persist file of any kind."""
    from ..persist import file_kind

    return load_arrays(path, kind=file_kind(path))


def _calibration_payload(calibration) -> tuple[dict, dict] | None:
    """The calibration's own file contents (arrays, header), to embed in the model file."""
    if not hasattr(calibration, "save"):
        warnings.warn(
            f"calibration {type(calibration).__name__} has no save(); the model file "
            "will not carry it, and evaluating it will need --calibration",
            TuskWarning,
            stacklevel=3,
        )
        return None
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "calibration.safetensors"
        calibration.save(path)
        try:
            return _read_any(path)
        except ModelFileError as exc:
            raise ModelFileError(
                f"calibration {type(calibration).__name__} does not save as a "
                f"tusk.persist file, so it cannot be embedded: {exc}"
            ) from exc


def _loader(target: str, source, what: str):
    """The function ``module:attr[.attr]`` names, imported when asked for."""
    module, _, attrs = target.partition(":")
    try:
        return functools.reduce(getattr, attrs.split("."), importlib.import_module(module))
    except (ImportError, AttributeError) as exc:
        raise ModelFileError(
            f"{source}: {what} needs {target}, which is not available ({exc})"
        ) from exc


def _calibration_loader(kind: str, source):
    target = CALIBRATION_LOADERS.get(kind, _DEFAULT_CAL_LOADER)
    return _loader(target, source, f"a calibration of kind {kind!r}")


def load_calibration_file(path: str | Path):
    """Load a probe calibration file of any kind tusk knows (tusk.calibration's, synthetic)."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: calibration file not found")
    _, header = _read_any(path)
    return _calibration_loader(header.get("kind", ""), path)(path)


def _load_calibration(arrays: dict, header: dict, source: Path):
    kind = header.get("kind", "")
    loader = _calibration_loader(kind, source)
    own = {k: v for k, v in header.items() if k not in ("kind", "conventions", "tusk_version")}
    with tempfile.TemporaryDirectory() as tmp:
        path = save_arrays(Path(tmp) / "calibration.safetensors", arrays, own, kind=kind)
        try:
            return loader(path)
        except ModelFileError as exc:  # name the model file, not the temporary copy
            message = str(exc).replace(str(path), f"{source} (its embedded calibration)")
            raise ModelFileError(message) from None


def load_model(path: str | Path):
    """Read a model file of any kind tusk writes: a :class:`WrenchModel` (``tusk train``), or
    the kind its header names in :data:`MODEL_LOADERS` (the augmented model of ``tusk diagnose
    --augment``, the linear model), each a wrench model of the same contract.

    Raises
    ------
    ModelFileError
        Not a tusk wrench model, another conventions version, tensors that do not match the
        declared architecture (:mod:`tusk.learning.filecheck`), or an unreadable calibration.
    """
    from ..persist import file_kind

    path = Path(path)
    kind = file_kind(path)
    if kind in MODEL_LOADERS:
        return _loader(MODEL_LOADERS[kind], path, f"a model of kind {kind!r}")(path)
    return load_wrench_model(path)


def load_wrench_model(path: str | Path) -> WrenchModel:
    """Read a file written by :meth:`WrenchModel.save` (``tusk train``)."""
    path = Path(path)
    arrays, header = load_arrays(path, kind=MODEL_KIND)
    if header.get("format_version") not in READ_VERSIONS:
        raise ModelFileError(
            f"{path}: model format {header.get('format_version')!r}, this tusk "
            f"reads {' and '.join(map(str, READ_VERSIONS))}"
        )
    check_header(path, header)
    try:
        spec = model_spec(header["model"])
        arch = header["architecture"]
        norm = header["normalization"]
        weights = {k: v for k, v in arrays.items() if not k.startswith(_CAL_PREFIX)}
        extra_inputs = header.get("extra_inputs") or ()
        if not isinstance(extra_inputs, list | tuple) or not all(
            isinstance(c, str) for c in extra_inputs
        ):
            raise ModelFileError(
                f"{path}: header 'extra_inputs' is {extra_inputs!r}, expected a list of column "
                "names; is this a model file tusk wrote?"
            )
        check_model_file(path, header, weights, spec.structure, spec.n_obs + len(extra_inputs))
        cal_arrays = {
            k[len(_CAL_PREFIX) :]: v for k, v in arrays.items() if k.startswith(_CAL_PREFIX)
        }
        calibration = (
            _load_calibration(cal_arrays, header["calibration"], path)
            if header.get("calibration")
            else None
        )
        if arch.get("activation", "tanh") != "tanh":
            raise ModelFileError(f"{path}: activation {arch['activation']!r} is not supported")
        info = {k: v for k, v in header.items() if k in ("training", "data")}
        return WrenchModel(
            spec,
            weights,
            norm,
            width=arch["width"],
            depth=arch["depth"],
            u0_deg=header.get("u0_deg", (0.0,) * N_U),
            scaling=header.get("scaling", "none"),  # files from before the option: dimensional
            calibration=calibration,
            info=info,
            extra_inputs=tuple(extra_inputs),
        )
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, ModelFileError):
            raise
        if isinstance(exc, ConfigError):
            raise ModelFileError(f"{path}: {exc}") from exc
        raise ModelFileError(f"{path}: malformed wrench-model header ({exc!r})") from exc
