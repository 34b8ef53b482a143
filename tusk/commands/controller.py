"""``tusk controller``: the controller set-up file; and the options every flying command shares.

``tusk track``, ``tusk onboard`` and ``tusk demo`` take ``--controller FILE`` (a
:class:`tusk.controller.ControllerSetup` in TOML) and the per-flag options of
:func:`add_controller_options`, which override the file's entries; :func:`controller_from_args`
is the one place that turns both into the set-up flown.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from . import add_common, emit_json

GROUP_HELP = "the controller set-up file (backend, limits, weights, target, MPC, servo)"


def register(commands) -> None:
    commands.group("controller", GROUP_HELP)
    p = commands.add(
        "init",
        "write the default controller set-up, with a comment per key",
        group="controller",
        description="Write the default controller set-up (the one tusk track, onboard and demo "
        "fly without --controller) as a commented TOML file; the options of tusk track set "
        "entries.\n\nexample:\n  tusk controller init --out controller.toml\n"
        "  tusk controller init --out fixed.toml --weights fixed --backend osqp",
    )
    p.add_argument("--out", type=Path, default=Path("controller.toml"), help="file to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    add_controller_options(p, with_file=False)
    add_common(p, json_help="also write the set-up as JSON")
    p.set_defaults(func=_init)

    p = commands.add(
        "show",
        "print a controller set-up resolved (its weights as numbers at a speed)",
        group="controller",
        description="Read a controller file (every key checked), print it in full with the "
        "defaults filled in, and the wrench weights W, l0, l1 it gives at each --speed.\n\n"
        "example:\n  tusk controller show controller.toml --speed 10 14",
    )
    p.add_argument("file", type=Path, metavar="FILE", help="controller file (TOML)")
    p.add_argument(
        "--speed",
        type=float,
        nargs="+",
        default=[10.0],
        metavar="V",
        help="airspeeds [m/s] to resolve the weights at (default 10)",
    )
    p.add_argument(
        "--rate",
        type=float,
        default=100.0,
        metavar="HZ",
        help="control rate [Hz] the weights are for (default 100; the coefficients rule's "
        "smoothing is a time constant, so l1 grows with the rate)",
    )
    add_common(p, json_help="also write the resolved set-up as JSON")
    p.set_defaults(func=_show)


def add_controller_options(p: argparse.ArgumentParser, *, with_file: bool = True) -> None:
    """``--controller FILE`` and the options that override its entries (default: the file's)."""
    g = p.add_argument_group("controller set-up (override --controller FILE's entries)")
    if with_file:
        g.add_argument(
            "--controller",
            type=Path,
            metavar="FILE",
            help="controller set-up (TOML, `tusk controller init`); default the built-in one",
        )
    g.add_argument("--backend", help="allocation backend (box, osqp, ..., or mpc)")
    g.add_argument(
        "--weights",
        choices=("coefficients", "fixed"),
        help="weights rule: coefficients (W as aerodynamic coefficients at the measured "
        "airspeed) or fixed (W = I, l0 1e-4, l1 1e-3: the allocation defaults)",
    )
    g.add_argument("--kappa", type=float, help="coefficients rule: l1 over the control power")
    g.add_argument("--l0", type=float, help="fixed rule: weight of ||u - u_trim||^2")
    g.add_argument("--l1", type=float, help="fixed rule: weight of ||u - u_prev||^2")
    g.add_argument("--limit", type=float, metavar="DEG", help="position limits +-DEG")
    g.add_argument(
        "--rate-limit", type=float, metavar="DEG_S", help="servo rate limit [deg/s] (inf: none)"
    )
    g.add_argument(
        "--linearize",
        choices=("previous", "trim"),
        help="where models that are not control-affine are linearized",
    )
    g.add_argument(
        "--servo-from",
        type=Path,
        metavar="DIAG",
        help="the servo model ([servo]: delay, lag, rate) from a diagnosis: the JSON of "
        "`tusk diagnose --json` or an augmented model (`--augment`); the MPC plans with it",
    )
    g.add_argument("--horizon", type=int, metavar="N", help="MPC horizon [steps] (backend mpc)")


def controller_from_args(args: argparse.Namespace, *, target: str | None = None):
    """The :class:`ControllerSetup` flown: ``--controller FILE`` (or the default), with every
    option given on the command line replacing its entry; ``target`` (``attitude``,
    ``setup`` or a run file) sets the target rule."""
    from ..controller import ControllerSetup
    from ..errors import ConfigError

    path = getattr(args, "controller", None)
    setup = ControllerSetup.from_toml(path) if path is not None else ControllerSetup()
    changes: dict = {}
    if args.backend is not None:
        changes["backend"] = args.backend
    if args.weights is not None:
        changes["weights_rule"] = args.weights
    rule = changes.get("weights_rule", setup.weights_rule)
    for key in ("kappa", "l0", "l1"):
        value = getattr(args, key)
        if value is None:
            continue
        if (key == "kappa") != (rule == "coefficients"):
            raise ConfigError(
                f"--{key}",
                f"does not apply to the {rule} weights rule "
                "(--kappa: coefficients; --l0, --l1: fixed)",
            )
        changes[key] = value
    if args.limit is not None:
        if not args.limit > 0:
            raise ConfigError("--limit", f"{args.limit}; give the position limit +-DEG, > 0")
        changes.update(lower_deg=-args.limit, upper_deg=args.limit)
    if args.rate_limit is not None:
        changes["rate_dps"] = args.rate_limit
    if args.linearize is not None:
        changes["linearize"] = args.linearize
    if getattr(args, "servo_from", None) is not None:
        from ..allocation.servo import servo_from_file

        changes["servo"] = servo_from_file(args.servo_from)
    if getattr(args, "horizon", None) is not None:
        from dataclasses import replace

        try:
            changes["mpc"] = replace(setup.mpc, horizon=args.horizon)
        except ConfigError as exc:
            raise ConfigError("--horizon", exc.problem) from None
    if target is not None:
        if target in ("attitude", "setup"):
            changes.update(target_rule=target, target_file=None)
        else:
            if not Path(target).is_file():
                raise ConfigError("--target", f"{target}: neither attitude nor setup nor a file")
            changes.update(target_rule="file", target_file=str(Path(target).resolve()))
    if not changes:
        return setup
    try:
        return setup.replace(**changes)
    except ConfigError as exc:
        flag = {
            "allocation.backend": "--backend",
            "limits.rate_dps": "--rate-limit",
            "limits.lower_deg": "--limit",
            "mpc.horizon": "--horizon",
        }.get(exc.key, exc.key)
        raise ConfigError(flag, exc.problem, path=path) from None


def _init(args: argparse.Namespace) -> int:
    from ..errors import ConfigError

    if args.out.exists() and not args.force:
        raise ConfigError("--out", f"{args.out} exists; choose another path or add --force")
    setup = controller_from_args(args)
    setup.to_toml(args.out)
    print(f"wrote {args.out}: {setup.describe()}")
    emit_json(args, setup.to_dict())
    return 0


def _show(args: argparse.Namespace) -> int:
    from ..controller import ControllerSetup
    from ..controller.setup import weight_text

    setup = ControllerSetup.from_toml(args.file)
    print(setup.to_toml(comments=False), end="")
    print(f"\n# {setup.describe()}")
    resolved = {}
    for v in args.speed:
        if not (math.isfinite(v) and v > 0):
            from ..errors import ConfigError

            raise ConfigError("--speed", f"{v}; give airspeeds > 0 [m/s]")
        W, l0, l1 = setup.weights_at(v, args.rate)
        w = "I" if W is None else "[" + ", ".join(f"{x:.4g}" for x in W) + "]"
        l0 = weight_text(l0, ".4g")
        print(f"# at {v:g} m/s, {args.rate:g} Hz: W = {w}, l0 = {l0}, l1 = {l1:.4g}")
        resolved[f"{v:g}"] = setup.resolved(v, args.rate).to_dict()["weights"]
    emit_json(args, {"setup": setup.to_dict(), "file": str(args.file), "resolved": resolved})
    return 0
