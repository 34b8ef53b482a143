"""Registry of allocation backends, by name.

Names: ``closed-form``, ``closed-form-clip``, ``box`` (numpy only), ``osqp``, ``cvxpy``,
``qpsolvers:NAME`` for each solver qpsolvers finds, ``casadi`` (qpOASES) and ``casadi:PLUGIN``.
Availability is probed without importing the solver libraries where possible
(``importlib.util.find_spec``), so ``import tusk.allocation`` stays light; a backend module is
imported when a backend of that kind is first built.
"""

from __future__ import annotations

import importlib
import importlib.util
from functools import cache

from ...errors import BackendNotFound
from .base import Backend

# name -> (module, class, python package it needs, tusk extra)
_FIXED: dict[str, tuple[str, str, str | None, str | None]] = {
    "closed-form": ("closed_form_", "ClosedFormBackend", None, None),
    "closed-form-clip": ("closed_form_", "ClosedFormClipBackend", None, None),
    "box": ("box_", "BoxBackend", None, None),
    "osqp": ("osqp_", "OSQPBackend", "osqp", "osqp"),
    "cvxpy": ("cvxpy_", "CvxpyBackend", "cvxpy", "cvxpy"),
}
# family prefix -> (module, class, package, extra, keyword that takes the part after ':')
_FAMILIES: dict[str, tuple[str, str, str, str, str]] = {
    "qpsolvers": ("qpsolvers_", "QpsolversBackend", "qpsolvers", "qpsolvers", "solver"),
    "casadi": ("casadi_", "CasadiBackend", "casadi", "casadi", "plugin"),
}


def _installed(package: str | None) -> bool:
    return package is None or importlib.util.find_spec(package) is not None


def _module(name: str):
    return importlib.import_module(f"{__name__}.{name}")


def available_backends() -> list[str]:
    """Names of the backends usable here, the numpy-only ones first.

    Probing the qpsolvers and CasADi families imports those libraries (about 0.7 s, once).
    """
    return list(_available())


@cache
def _available() -> tuple[str, ...]:
    names = [name for name, (_, _, package, _) in _FIXED.items() if _installed(package)]
    if _installed("qpsolvers"):
        names += [f"qpsolvers:{s}" for s in _module("qpsolvers_").installed_solvers()]
    if _installed("casadi"):
        for plugin in _module("casadi_").installed_plugins():
            names.append("casadi" if plugin == "qpoases" else f"casadi:{plugin}")
    return tuple(names)


def _resolve(name: str) -> tuple[type[Backend], dict]:
    """The backend class for ``name`` and the keyword its ``:suffix`` fills."""
    if not isinstance(name, str):
        raise BackendNotFound(f"backend must be a name, got {type(name).__name__}")
    if name in _FIXED:
        module, cls, package, extra = _FIXED[name]
        kwargs: dict = {}
    else:
        family, _, suffix = name.partition(":")
        if family not in _FAMILIES or (family == "qpsolvers" and not suffix):
            raise BackendNotFound(
                f"unknown allocation backend '{name}' (available: {available_backends()})"
            )
        module, cls, package, extra, keyword = _FAMILIES[family]
        kwargs = {keyword: suffix} if suffix else {}
    if not _installed(package):
        raise BackendNotFound(
            f"backend '{name}' needs '{package}', which is not installed "
            f"(available: {available_backends()}); install it with "
            f"`pip install 'tusk-control[{extra}]'`"
        )
    return getattr(_module(module), cls), kwargs


def make_backend(name: str, n: int, m: int = 0, **options) -> Backend:
    """A new backend ``name`` set up for ``n`` actuators and ``m`` rows of ``G u <= h``.

    Raises
    ------
    BackendNotFound
        for an unknown name (the message lists the available ones) or a missing library (the
        message names the extra to install).
    AllocationError
        for options the backend rejects, or ``m > 0`` on a box-only backend.
    """
    cls, kwargs = _resolve(name)
    return cls(n, m, **kwargs, **options)


def backend_is_exact(name: str) -> bool:
    """Whether ``name`` gives answers exact to rounding (active-set or direct methods)."""
    cls, kwargs = _resolve(name)
    if "solver" in kwargs:
        return kwargs["solver"] in _module("qpsolvers_").EXACT_SOLVERS
    if cls.__name__ == "CasadiBackend":
        return kwargs.get("plugin", "qpoases") in _module("casadi_").EXACT_PLUGINS
    return bool(cls.exact)


__all__ = ["Backend", "available_backends", "backend_is_exact", "make_backend"]
