"""The augmented model: a base wrench model with the diagnosed effects' fixes applied.

It is a wrench model itself (the model contract: ``observation``, ``observation_frame``,
``affine_terms``, ``predict``, ``save``, ``header``), so every command that loads a model takes
it through :func:`tusk.learning.load_model`. Each fix, as applied:

==========================  ========================================================  =========
family                      fix                                                       per frame
==========================  ========================================================  =========
actuator-dynamics           the model sees the estimated applied deflection: the      no (1)
                            servo estimate's response to the command history,
                            through the model's B; ``servo`` holds the estimate for
                            the controller and the MPC
sensor-dynamics             the probe and tap pressures are de-lagged before the      no (2)
                            observation, p + lag dp/dt per column
measurement-delay           the predicted wrench is delayed by the estimate (the      no (3)
                            measured stream is y(t - d))
control-nonlinearity        the fitted terms in u added (even: q u^2 and products,    yes
                            odd: |u| u and u^3, through B or scaled by q)
unused-channel              z and z^2 of the column added (z standardized); the       needs it
                            observation carries the column, a frame without it stops
periodic, drift             per-run nuisances: a sinusoid, a re-tare and trend per    no (4)
                            run, fitted on the run's residual (:meth:`corrected_wrench`)
==========================  ========================================================  =========

(1) a controller plans over ``servo`` instead (the MPC, a lag-aware command); (2) a frame has
no history; (3) a stream alignment of recorded runs; (4) corrections of the recorded wrench.
``affine_terms`` of one frame is therefore the base model's A, B plus the terms that are
functions of the frame: the fixes of recorded runs are in :meth:`predict_run`, which ``tusk
evaluate`` and ``tusk diagnose`` use.

Rounds of ``tusk diagnose --iterate`` nest: the base of round k + 1 is the augmented model of
round k. The file holds every round (``layers``, innermost first) and names the first base
model's file by path and SHA-256; loading checks both.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..allocation.servo import ServoModel
from ..errors import ModelFileError
from ..learning.observation import missing_frame_channel
from ..persist import file_sha256, fingerprint, load_arrays, save_arrays
from ..runs import CONTROLS, PROBE_PORTS, WRENCH, Run
from .actuator import delayed, servo_response
from .base import BaseModel, control_matrix, predict_run
from .candidates import actuator, delay, drift, nonlinear, periodic, sensor, unused
from .candidates.common import smooth
from .selection.nulltest import apply_coefficients

KIND = "tusk-augmented-model"
FORMAT_VERSION = 2
Q_COLUMN = "q_proxy_pa"  # the observation column the q-scaled nonlinear terms read
_CENTRE = [PROBE_PORTS.index(c) for c in nonlinear.CENTRE_PORTS]


def _n_obs(model) -> int:
    return int(model.n_obs)


class AugmentedModel:
    """A base model plus one round of fixes (see the module docstring).

    Parameters
    ----------
    base : the model the round was diagnosed on (a :class:`~tusk.residuals.base.BaseModel`:
        a learned model, the linear model, or the augmented model of the round before).
    terms : model terms in selection order: ``{"family", "term", "coef", "shared"}``; ``coef``
        applies to the term's features standardized by ``scale``.
    scale : (6,) residual scale [N, N m] the coefficients are relative to.
    wrench_shift_s : measurement delay: the measured wrench is the model's at t - this [s].
    per_run : per-run fixes ``{"family", "term"}`` (drift, periodic).
    base_path : the base model's file (the first round's), recorded with its SHA-256.
    data : what the round was fitted on: ``{"name", "runs", "fingerprint"}``.
    """

    def __init__(
        self,
        base: BaseModel,
        terms: list[dict],
        scale,
        wrench_shift_s: float = 0.0,
        per_run: list[dict] | None = None,
        *,
        base_path: str | None = None,
        data: dict | None = None,
    ) -> None:
        self.base = base
        self.terms = [{**t, "coef": np.asarray(t["coef"], dtype=float)} for t in terms]
        self.scale = np.asarray(scale, dtype=float)
        self.wrench_shift_s = float(wrench_shift_s)
        self.per_run = list(per_run or [])
        self.base_path = base_path
        self.data = dict(data or {})
        self.aux_columns = tuple(
            dict.fromkeys(
                [t["term"]["column"] for t in self.terms if t["family"] == unused.FAMILY]
                + [Q_COLUMN for t in self.terms if self._needs_q(t)]
            )
        )
        self.n_inner = _n_obs(base)
        self.bridged = getattr(base, "bridged", {})

    # -- what the model is -----------------------------------------------------------------
    @staticmethod
    def _needs_q(t: dict) -> bool:
        return t["family"] == nonlinear.FAMILY and t["term"]["kind"] == "q-poly"

    @property
    def layers(self) -> list[AugmentedModel]:
        """Every round, innermost first."""
        inner = self.base.layers if isinstance(self.base, AugmentedModel) else []
        return [*inner, self]

    @property
    def root(self) -> BaseModel:
        """The first round's base model."""
        return self.layers[0].base

    @property
    def fixes(self) -> list[str]:
        """The families fixed, every round, in order."""
        out = []
        for layer in self.layers:
            out += [t["family"] for t in layer.terms]
            out += [delay.FAMILY] if layer.wrench_shift_s else []
            out += [p["family"] for p in layer.per_run]
        return out

    @property
    def not_in_frames(self) -> list[str]:
        """The fixes a frame cannot carry (history or the recorded wrench): applied to
        recorded runs only; the servo estimate goes to the controller instead."""
        per_frame = (nonlinear.FAMILY, unused.FAMILY)
        return [f for f in dict.fromkeys(self.fixes) if f not in per_frame]

    @property
    def name(self) -> str:
        return f"{getattr(self.root, 'name', 'model')}+{'+'.join(self.fixes) or 'nothing'}"

    def __repr__(self) -> str:
        return f"AugmentedModel({getattr(self.root, 'name', '?')!r}, fixes={self.fixes})"

    @property
    def n_obs(self) -> int:
        return self.n_inner + len(self.aux_columns)

    @property
    def obs_names(self) -> tuple[str, ...]:
        inner = tuple(
            getattr(self.base, "obs_names", ()) or (f"o{i}" for i in range(self.n_inner))
        )
        return inner + self.aux_columns

    @property
    def taps(self) -> bool:
        return bool(getattr(self.base, "taps", True))

    @property
    def extra_inputs(self) -> tuple[str, ...]:
        """Run columns beyond the probes, taps and controls that the model reads."""
        inner = tuple(getattr(self.base, "extra_inputs", ()))
        return inner + tuple(c for c in self.aux_columns if c != Q_COLUMN and c not in inner)

    @property
    def input_columns(self) -> tuple[str, ...]:
        own = tuple(c for c in self.aux_columns if c != Q_COLUMN)
        return tuple(dict.fromkeys((*self.base.input_columns, *own)))

    @property
    def calibration(self):
        return getattr(self.root, "calibration", None)

    @calibration.setter
    def calibration(self, value) -> None:
        self.root.calibration = value

    @property
    def needs_calibration(self) -> bool:
        return bool(getattr(self.root, "needs_calibration", True))

    @property
    def affine(self) -> bool:
        """y is affine in u (``affine_terms`` exact): the base model is, and no term is
        nonlinear in u."""
        curved = any(t["family"] == nonlinear.FAMILY for layer in self.layers for t in layer.terms)
        return bool(getattr(self.root, "affine", True)) and not curved

    @property
    def spec(self):
        """The base model's spec, named after this model; ``unstructured`` when a term is
        nonlinear in u (so the tracking loop linearizes at the previous command)."""
        spec = getattr(self.root, "spec", None)
        if spec is None or not dataclasses.is_dataclass(spec):
            return None
        curved = any(t["family"] == nonlinear.FAMILY for layer in self.layers for t in layer.terms)
        return dataclasses.replace(
            spec, name=self.name, structure="unstructured" if curved else spec.structure
        )

    @property
    def trained_on(self) -> tuple[str, ...]:
        """The runs the base model was trained on (the diagnosis runs stay usable: every round
        is scored on held-out folds of them)."""
        return tuple(getattr(self.root, "trained_on", ()))

    @property
    def servo(self) -> ServoModel | None:
        """The servo estimate (actuator dynamics) of the first round that found one."""
        for layer in self.layers:
            for t in layer.terms:
                if t["family"] == actuator.FAMILY:
                    return ServoModel.from_dict(t["term"]["actuator"], source="diagnosis")
        return None

    # -- observation -----------------------------------------------------------------------
    def _delagged(self, run: Run) -> Run:
        """The run with this round's tubing lags undone: p + lag dp/dt per column."""
        fixed = {}
        for t in self.terms:
            if t["family"] != sensor.FAMILY:
                continue
            cols, lags = t["term"]["columns"], np.atleast_1d(t["coef"])
            rates = sensor.rates_of(run, cols, t["term"]["cutoff_hz"])
            for j, c in enumerate(cols):
                fixed[c] = fixed.get(c, run[c]) + lags[j] * rates[:, j]
        return run.with_columns(**fixed) if fixed else run

    def _aux(self, run: Run) -> np.ndarray:
        cols = []
        for c in self.aux_columns:
            if c == Q_COLUMN:
                cols.append(nonlinear.centre_q(run, run["t_s"]))
            else:
                run.require((c,), f"model '{self.name}' (an input its fix added)")
                cols.append(np.asarray(run[c], dtype=float))
        return np.column_stack(cols) if cols else np.empty((len(run), 0))

    def _inner_obs(self, run: Run, how: str, invalid: str) -> np.ndarray:
        if how == "observation" and hasattr(self.base, "observation"):
            return np.asarray(self.base.observation(run, invalid=invalid), dtype=float)
        return np.asarray(self.base.observe(run), dtype=float)

    def observe(self, run: Run) -> np.ndarray:
        """o of every sample (the diagnosis' view: calibration gaps bridged)."""
        return np.hstack(
            [self._inner_obs(self._delagged(run), "observe", "raise"), self._aux(run)]
        )

    def observation(self, run: Run, calibration=None, *, invalid: str = "raise") -> np.ndarray:
        """o of every sample: the base model's observation of the de-lagged pressures, then
        the columns the fixes read (``aux_columns``)."""
        if calibration is not None:
            self.calibration = calibration
        inner = self._inner_obs(self._delagged(run), "observation", invalid)
        return np.hstack([inner, self._aux(run)])

    def observation_frame(self, pressures_pa, taps_pa, rho_kgm3: float, extra=None) -> np.ndarray:
        """One onboard frame -> o. ``extra``: {column: value} of channels beyond the probes and
        taps; a column the model reads that the frame lacks raises
        :class:`~tusk.errors.ConfigError`."""
        if isinstance(self.base, AugmentedModel):
            inner = self.base.observation_frame(pressures_pa, taps_pa, rho_kgm3, extra)
        elif getattr(self.base, "extra_inputs", ()):
            inner = self.base.observation_frame(pressures_pa, taps_pa, rho_kgm3, extra=extra)
        else:
            inner = self.base.observation_frame(pressures_pa, taps_pa, rho_kgm3)
        aux = []
        for c in self.aux_columns:
            if c == Q_COLUMN:
                p = np.asarray(pressures_pa, dtype=float)
                aux.append(max(float(np.mean(p[_CENTRE])), 0.0))
            elif extra is not None and c in extra:
                aux.append(float(extra[c]))
            else:
                raise missing_frame_channel(self.name, c)
        return np.concatenate([np.asarray(inner, dtype=float), aux])

    def flow(self, pressures_pa, rho_kgm3) -> np.ndarray:
        """The flow (N, 6) of the base model's calibrated probes."""
        return self.root.flow(pressures_pa, rho_kgm3)

    def airspeed_mps(self, o) -> float:
        """The airspeed [m/s] measured in o (the base model's entries come first); NaN for a
        base model that measures none (the linear model on raw pressures)."""
        measure = getattr(self.root, "airspeed_mps", None)
        o = np.asarray(o, dtype=float)
        return float("nan") if measure is None else measure(o[..., : _n_obs(self.root)])

    # -- prediction ------------------------------------------------------------------------
    def _split(self, o: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return o[:, : self.n_inner], o[:, self.n_inner :]

    def _sample_terms(self, o_in, aux, u, b=None) -> np.ndarray:
        """The terms that are functions of one sample (unused channel, nonlinearity)."""
        out = np.zeros((len(o_in), len(WRENCH)))
        for t in self.terms:
            fam, term = t["family"], t["term"]
            if fam == unused.FAMILY:
                z = (aux[:, self.aux_columns.index(term["column"])] - term["center"]) / term[
                    "scale"
                ]
                x = np.column_stack([z, z**2 - 1.0])
            elif fam == nonlinear.FAMILY:
                if b is None:
                    b = control_matrix(self.base, o_in, u)
                q = aux[:, self.aux_columns.index(Q_COLUMN)] if self._needs_q(t) else None
                x = nonlinear.features(u, b, q, term)
            else:
                continue
            x = x / self.scale[:, None] if x.ndim == 3 else x
            out += apply_coefficients(x, t["coef"]) * self.scale
        return out

    def predict(self, o, u) -> np.ndarray:
        """The wrench (N, 6) [N, N m] (or (6,)) for observations o and applied deflections u
        [deg], sample by sample (the fixes of recorded runs are in :meth:`predict_run`)."""
        o, u = np.asarray(o, dtype=float), np.asarray(u, dtype=float)
        one = o.ndim == 1
        o2, u2 = np.atleast_2d(o), np.atleast_2d(u)
        o_in, aux = self._split(o2)
        y = np.asarray(self.base.predict(o_in, u2), dtype=float) + self._sample_terms(
            o_in, aux, u2
        )
        return y[0] if one else y

    def affine_terms(self, o, u0=None) -> tuple[np.ndarray, np.ndarray]:
        """A, B with y = A + B u: exact where every term is affine in u, else the
        linearization at ``u0`` (default zero) by central differences."""
        o = np.asarray(o, dtype=float)
        one = o.ndim == 1
        o2 = np.atleast_2d(o)
        o_in, aux = self._split(o2)
        curved = any(t["family"] == nonlinear.FAMILY for t in self.terms)
        if not curved:
            a, b = _affine(self.base, o_in, u0)
            a = a + self._sample_terms(o_in, aux, np.zeros((len(o2), len(CONTROLS))))
        else:
            u_0 = np.zeros(len(CONTROLS)) if u0 is None else np.asarray(u0, dtype=float)
            u_0 = np.broadcast_to(u_0, (len(o2), len(CONTROLS)))
            h = 1.0  # [deg]: the terms are low-order polynomials in u / 20 deg
            b = np.empty((len(o2), len(WRENCH), len(CONTROLS)))
            for j in range(len(CONTROLS)):
                step = np.zeros(len(CONTROLS))
                step[j] = h
                b[:, :, j] = (self.predict(o2, u_0 + step) - self.predict(o2, u_0 - step)) / (
                    2 * h
                )
            a = self.predict(o2, u_0) - np.einsum("ncj,nj->nc", b, u_0)
        return (a[0], b[0]) if one else (a, b)

    def predict_run(self, run: Run) -> np.ndarray:
        """The wrench (N, 6) [N, N m] the balance records in ``run``: the base model's on the
        de-lagged pressures, at the applied deflection, every term, shifted by the delay."""
        t = run["t_s"]
        fixed = self._delagged(run)
        o_in = self._inner_obs(fixed, "observe", "raise")
        aux = self._aux(run)
        u = run.matrix(CONTROLS)
        y = predict_run(self.base, fixed, o=o_in, u=u)
        b = None
        for tm in self.terms:
            if tm["family"] in (actuator.FAMILY, nonlinear.FAMILY) and b is None:
                b = control_matrix(self.base, smooth(t, o_in), u)  # as the diagnosis fits it
            if tm["family"] == actuator.FAMILY:
                applied = servo_response(ServoModel.from_dict(tm["term"]["actuator"]), t, u)
                x = np.einsum("ncj,nj->nc", b, applied - u)[:, :, None] / self.scale[:, None]
                y = y + apply_coefficients(x, tm["coef"]) * self.scale
        y = y + self._sample_terms(o_in, aux, u, b)
        return delayed(t, y, self.wrench_shift_s) if self.wrench_shift_s else y

    def corrected_wrench(self, run: Run, yhat: np.ndarray | None = None) -> np.ndarray:
        """The run's measured wrench with every round's per-run fixes removed (a re-tare and
        trend, a sinusoid), fitted jointly on the run's residual against ``yhat`` (default
        :meth:`predict_run`)."""
        y = run.matrix(WRENCH)
        fixes = [p for layer in self.layers for p in layer.per_run]
        if not fixes:
            return y
        yhat = self.predict_run(run) if yhat is None else yhat
        t = run["t_s"]
        cols = []
        for p in fixes:
            if p["family"] == drift.FAMILY:
                cols += [np.ones(len(t)), *drift.legendre_basis(t, p["term"]["order"]).T]
            elif p["family"] == periodic.FAMILY:
                w = 2 * np.pi * p["term"]["frequency_hz"] * t
                cols += [np.sin(w), np.cos(w)]
        x = np.column_stack(cols)
        r = y - yhat
        ok = np.isfinite(r).all(axis=1)
        coef, *_ = np.linalg.lstsq(x[ok], r[ok], rcond=None)
        return y - x @ coef

    def run_arrays(self, run: Run):
        """The run as :class:`tusk.learning.RunArrays` with this model's prediction (what
        ``tusk evaluate`` scores); samples without a flow estimate are left out."""
        from ..learning.dataset import RunArrays, run_speed_mps

        o = self.observation(run, invalid="nan")
        good = np.isfinite(o).all(axis=1)
        yhat = self.predict_run(run)
        y = self.corrected_wrench(run, yhat)
        n_bad = int(len(o) - good.sum())
        stage = run.meta.get("stage")
        return RunArrays(
            run.name,
            o[good],
            run.matrix(CONTROLS)[good],
            y[good],
            run_speed_mps(run, o[good]),
            None if stage is None else str(stage),
            n_bad,
            None if n_bad == 0 else np.flatnonzero(good),
            yhat=yhat[good],
        )

    # -- file ------------------------------------------------------------------------------
    def header(self) -> dict:
        """What the file says besides the arrays (the base model is added by :meth:`save`)."""
        servo = self.servo
        return {
            "format_version": FORMAT_VERSION,
            "model": self.name,
            "observation": list(self.obs_names),
            "controls": list(CONTROLS),
            "wrench": list(WRENCH),
            "extra_inputs": list(self.extra_inputs),
            "servo": None if servo is None else servo.to_dict(),
            "fixes": self.fixes,
            "layers": [
                {
                    "terms": [
                        {"family": t["family"], "term": t["term"], "shared": bool(t["shared"])}
                        for t in layer.terms
                    ],
                    "wrench_shift_s": layer.wrench_shift_s,
                    "per_run": layer.per_run,
                    "data": layer.data,
                }
                for layer in self.layers
            ],
        }

    def save(self, path: str | Path) -> Path:
        """Write every round to ``path``; the base model's file is named by path and SHA-256
        (a base model held only in memory is first written next to it, ``*.base.safetensors``)."""
        path = Path(path)
        first = self.layers[0]
        if first.base_path is None:
            base_file = path.with_name(path.stem + ".base.safetensors")
            first.base.save(base_file)
            first.base_path = str(base_file)
        base_file = Path(first.base_path)
        if not base_file.is_file():
            raise ModelFileError(
                f"{base_file}: the base model file is missing; cannot save {path}"
            )
        try:
            recorded = str(base_file.resolve().relative_to(path.resolve().parent))
        except ValueError:
            recorded = str(base_file.resolve())
        arrays = {}
        for k, layer in enumerate(self.layers):
            arrays[f"layer{k}.scale"] = layer.scale
            for i, t in enumerate(layer.terms):
                arrays[f"layer{k}.term{i}.coef"] = np.atleast_1d(t["coef"])
        header = self.header()
        from ..persist import file_kind

        header["base_model"] = {
            "path": recorded,
            "sha256": file_sha256(base_file),
            "kind": file_kind(base_file),
        }
        return save_arrays(path, arrays, header, kind=KIND)


def _affine(model, o: np.ndarray, u0) -> tuple[np.ndarray, np.ndarray]:
    if u0 is not None and isinstance(model, AugmentedModel):
        return model.affine_terms(o, u0)
    a, b = model.affine_terms(o) if u0 is None else _at(model, o, u0)
    return np.asarray(a, dtype=float), np.asarray(b, dtype=float)


def _at(model, o, u0):
    inner = getattr(model, "model", model)  # a LearnedModel's WrenchModel takes u0
    try:
        return inner.affine_terms(o, u0)
    except TypeError:
        return model.affine_terms(o)


def data_record(data, name: str = "") -> dict:
    """What a round was fitted on: the data's name, its runs, and a fingerprint of them."""
    return {
        "name": name,
        "runs": [r.name for r in data.runs],
        "fingerprint": fingerprint(data.t, data.u, data.y),
    }


def load_augmented(path: str | Path, *, base: BaseModel | None = None) -> AugmentedModel:
    """Read a file written by :meth:`AugmentedModel.save`; the base model is loaded from the
    path recorded in it (relative to the file, else as written) and checked against its
    SHA-256, unless ``base`` is given."""
    path = Path(path)
    arrays, header = load_arrays(path, kind=KIND)
    if header.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(
            f"{path}: augmented-model format {header.get('format_version')!r}, this tusk "
            f"reads {FORMAT_VERSION}; run tusk diagnose --augment again"
        )
    if base is None:
        base = _recorded_base(path, header.get("base_model") or {})
    model = base
    try:
        for k, layer in enumerate(header["layers"]):
            terms = [
                {**t, "coef": arrays[f"layer{k}.term{i}.coef"]}
                for i, t in enumerate(layer["terms"])
            ]
            model = AugmentedModel(
                model,
                terms,
                arrays[f"layer{k}.scale"],
                float(layer.get("wrench_shift_s", 0.0)),
                list(layer.get("per_run", [])),
                data=layer.get("data"),
            )
    except (KeyError, TypeError) as exc:
        raise ModelFileError(f"{path}: malformed augmented-model file ({exc!r})") from exc
    if not isinstance(model, AugmentedModel):
        raise ModelFileError(f"{path}: holds no round of fixes")
    model.layers[0].base_path = str(_base_file(path, header.get("base_model") or {}) or "")
    return model


def _base_file(path: Path, record: dict) -> Path | None:
    recorded = record.get("path")
    if not recorded:
        return None
    candidate = path.parent / recorded
    return candidate if candidate.is_file() else Path(recorded)


def _recorded_base(path: Path, record: dict) -> BaseModel:
    from .models import load_base_model

    base_file = _base_file(path, record)
    if base_file is None:
        raise ModelFileError(f"{path}: the file records no base model; it cannot be loaded")
    if not base_file.is_file():
        raise ModelFileError(
            f"{path}: its base model '{record['path']}' is not found (looked in {path.parent} "
            "and as written); put the base model file there, or run tusk diagnose --augment "
            "again"
        )
    actual = file_sha256(base_file)
    if record.get("sha256") and actual != record["sha256"]:
        raise ModelFileError(
            f"{path}: its base model '{base_file}' does not match the SHA-256 recorded "
            f"({record['sha256'][:12]}..., the file has {actual[:12]}...): it was changed or "
            "replaced; give the base model the fixes were fitted on, or diagnose again"
        )
    return load_base_model(base_file)
