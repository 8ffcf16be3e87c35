"""Exceptions raised by energyfn.

Every error a user can provoke with bad input derives from :class:`EnergyfnError`,
so callers can catch one class. Messages name the file, the field and the value.
"""

from __future__ import annotations

from enum import Enum


class EnergyfnError(Exception):
    """Base class of all energyfn errors."""


class CaseError(EnergyfnError, ValueError):
    """A case file (TOML or MATPOWER) is malformed or inconsistent.

    ``file`` and ``field`` say where; ``value`` what was found.
    """

    def __init__(self, message: str, *, file: str | None = None, field: str | None = None,
                 value: object = None):
        where = []
        if file:
            where.append(f"{file}")
        if field:
            where.append(f"field '{field}'")
        prefix = ": ".join(where)
        text = f"{prefix}: {message}" if prefix else message
        if value is not None:
            text += f" (got {value!r})"
        super().__init__(text)
        self.file = file
        self.field = field
        self.value = value


class NetworkError(EnergyfnError):
    """The network cannot be reduced (island without source, singular Y_beta, ...)."""


class ParameterError(EnergyfnError, ValueError):
    """A parameter key or value given by the user is invalid."""


class OutputError(EnergyfnError):
    """An output file or folder cannot be written (exists as a file, read-only, full disk,
    name too long): nothing is left half-written."""

    def __init__(self, message: str, *, path: str | None = None):
        self.path = path
        super().__init__(f"{path}: {message}" if path else message)


class ConvergenceError(EnergyfnError):
    """A Newton solve or optimisation did not converge."""

    def __init__(self, message: str, *, residual: float | None = None,
                 iterations: int | None = None):
        super().__init__(message)
        self.residual = residual
        self.iterations = iterations


class UnstableEquilibriumError(EnergyfnError):
    """An equilibrium was found but it is not small-signal stable."""

    def __init__(self, message: str, *, equilibrium=None):
        super().__init__(message)
        self.equilibrium = equilibrium


class NumericalError(EnergyfnError):
    """A computation produced NaN or Inf."""


class Status(str, Enum):
    """How a computation ended, beside its message (as diffrax's RESULTS): callers filter on
    it instead of parsing text. ``ok`` is the only status whose value may be used as is."""

    ok = "ok"
    not_converged = "not_converged"           # an optimiser gave no certified optimum
    integration_failed = "integration_failed"  # an integrator stopped with an error
    no_candidate = "no_candidate"             # nothing to compute from (no UEP, no boundary)
    no_exit_point = "no_exit_point"           # the fault-on trajectory never leaves the basin


def read_data_file(path, what: str) -> str:
    """The text of a data file (``what``: e.g. "MATPOWER file"), or a CaseError naming it:
    not found, or unreadable. Undecodable bytes are replaced, never raised."""
    from pathlib import Path

    p = Path(path)
    if not p.is_file():
        raise CaseError(f"{what} not found", file=str(p))
    try:
        return p.read_text(errors="replace")
    except OSError as exc:
        raise CaseError(f"cannot read {what}: {exc}", file=str(p)) from None


def in_words(obj) -> str:
    """An object as a message shows it, never its Python repr: a fault (anything with
    ``describe()``) as its name and description, a list or tuple as its items joined."""
    describe = getattr(obj, "describe", None)
    if callable(describe):
        name = getattr(obj, "name", None)
        return f"{name} ({describe()})" if name else describe()
    if isinstance(obj, (list, tuple, set, frozenset)):
        return ", ".join(in_words(v) for v in obj)
    return str(obj)


def one_of(values) -> str:
    """The allowed values for a message: 'a, b or c' (no tuple or list repr)."""
    vals = [str(v) for v in values]
    if len(vals) <= 1:
        return "".join(vals)
    return ", ".join(vals[:-1]) + " or " + vals[-1]
