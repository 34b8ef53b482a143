"""One exception hierarchy for tusk.

Every error tusk raises derives from :class:`TuskError` and, where one fits, from the matching
builtin too, so ``except ValueError`` keeps working for callers who do not know tusk. Exceptions
carry the data that explains them as attributes.
"""

from __future__ import annotations

from pathlib import Path


class TuskError(Exception):
    """Base class of every error raised by tusk."""


class TuskWarning(UserWarning):
    """Base class of every warning issued by tusk."""


class RunFormatError(TuskError, ValueError):
    """A run, sidecar or campaign file breaks the run format.

    Attributes
    ----------
    path : file at fault (or None for in-memory data).
    column : column at fault, if any.
    row : 1-based data row at fault (the header is row 0), if any.
    problem : what is wrong, in words.
    """

    def __init__(
        self,
        path: str | Path | None,
        problem: str,
        *,
        column: str | None = None,
        row: int | None = None,
        fix: str | None = None,
    ) -> None:
        self.path = None if path is None else Path(path)
        self.column = column
        self.row = row
        self.problem = problem
        self.fix = fix
        where = [f"{self.path}" if self.path is not None else "<in-memory run>"]
        if column is not None:
            where.append(f"column '{column}'")
        if row is not None:
            where.append(f"row {row}")
        message = f"{', '.join(where)}: {problem}"
        if fix:
            message += f" ({fix})"
        super().__init__(message)


class DimensionError(TuskError, ValueError):
    """An array has the wrong shape."""


class ConfigError(TuskError, ValueError):
    """A configuration file or mapping has an unknown key or a bad value.

    Attributes
    ----------
    key : dotted path of the offending entry, e.g. ``"servo.rate_limit_dps"``.
    path : the file it came from, if any (named first in the message).
    """

    def __init__(self, key: str, problem: str, *, path: str | Path | None = None) -> None:
        self.key = key
        self.problem = problem
        self.path = None if path is None else Path(path)
        where = "" if path is None else f"{path}: "
        super().__init__(f"{where}config '{key}': {problem}")


class NotFittedError(TuskError, AttributeError):
    """An estimator was used before ``fit``."""


class MissingOptionalDependency(TuskError, ImportError):
    """An optional dependency is needed and not installed.

    Attributes
    ----------
    package : the Python package that is missing.
    extra : the tusk extra that installs it (``pip install tusk-control[extra]``).
    """

    def __init__(self, package: str, extra: str, purpose: str) -> None:
        self.package = package
        self.extra = extra
        super().__init__(
            f"{purpose} needs '{package}', which is not installed; "
            f"install it with `pip install 'tusk-control[{extra}]'`"
        )


class ModelFileError(TuskError, ValueError):
    """A saved model or calibration file is unreadable, foreign or of another version."""


class CalibrationError(TuskError, ValueError):
    """Probe data cannot be calibrated or reduced (for example a zero pressure spread)."""


class AllocationError(TuskError, ValueError):
    """An allocation problem is ill-posed (shapes, non-finite data, bad weights or limits)."""


class BackendNotFound(TuskError, LookupError):
    """An allocation backend is unknown or its solver library is not installed."""


class LinkError(TuskError, OSError):
    """The serial link failed (port missing, peer gone)."""


class LinkTimeout(TuskError, TimeoutError):
    """No frame arrived from the peer within the allowed time."""


class ProtocolError(TuskError, ValueError):
    """A frame failed to decode (framing, CRC, length, unknown type or version)."""


def require(package: str, extra: str, purpose: str):
    """Import and return an optional dependency, or raise :class:`MissingOptionalDependency`.

    Parameters
    ----------
    package : importable module name, e.g. ``"torch"``.
    extra : the tusk extra that provides it, e.g. ``"torch"``.
    purpose : what needs it, for the message, e.g. ``"the neural probe calibrator"``.
    """
    import importlib

    try:
        return importlib.import_module(package)
    except ImportError as exc:
        raise MissingOptionalDependency(package, extra, purpose) from exc
