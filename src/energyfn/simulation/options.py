"""What a simulation is asked and what it answers: the options (SimOptions, with the IDAS
tolerances and linear solver chosen by size), the longest clearing time, the chunks a post-
fault run is integrated in, and the typed outcome and run status of a finished run.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum, StrEnum

import numpy as np

from ..tolerances import IDAS_LOOSE, IDAS_TIGHT, SAME_INSTANT
from ..errors import ParameterError, one_of


class Outcome(str, Enum):
    returned_to_sep = "returned_to_sep"
    other_equilibrium = "other_equilibrium"
    pole_slip = "pole_slip"
    sustained_oscillation = "sustained_oscillation"
    integration_failed = "integration_failed"
    no_slip_undamped = "no_slip_undamped"    # an undamped (marginal) SEP: no slip within the
    #                                          horizon, never settling: stable by simulation
    # simulate only (scenario(..., post_fault="any")): no stable post-fault SEP to return
    # to, the run made anyway from the pre-fault SEP; never stable for a verdict
    no_post_fault_sep = "no_post_fault_sep"  # Newton from the pre-fault SEP finds none
    post_fault_sep_unstable = "post_fault_sep_unstable"  # found, not small-signal stable


STABLE_OUTCOMES = (Outcome.returned_to_sep, Outcome.no_slip_undamped)


class RunStatus(StrEnum):
    """Whether a run's integration finished (``Trajectory.status``; the outcome says how)."""

    success = "success"
    failed = "failed"


EXPAND_MAX_N = 12           # SX-expand the (inlined) ODE for IDAS up to this many inverters:
#                             30 s run warm, SX vs MX: 18 vs 45 ms at 4, 31 vs 37 ms at 9,
#                             316 vs 214 ms at 20, 2.1 vs 0.6 s at 50 inverters
TIGHT_TOL_MAX_N = 50        # default IDAS tolerances 1e-8/1e-10 up to this many, 1e-6/1e-8 above
LINEAR_SOLVERS = ("qr", "csparse", "lapacklu", "lapackqr", "ldl")
LIMITED_MAX_STEPS = 3000    # IDAS steps per call in a limiting mode (C20; a healthy 0.1 s
#                             block takes < 1,000 at rtol 1e-10)
SPARSE_LU_MIN_N = EXPAND_MAX_N + 1  # IDAS's linear solver: CSparse's sparse LU from this many
#                             devices, CasADi's sparse QR below (benchmarks/bench_linsolve.py,
#                             warm 10 s run: equal up to 18 states; 0.07 vs 0.11 s at 106,
#                             2.07 vs 3.82 s at 400; dense LAPACK LU slower than both)


T_CLEAR_MAX = 30.0          # the longest clearing time (s) energyfn integrates: the default
#                             simulation horizon (t_end). A fault held longer is no transient-
#                             stability question, and the fault-on run (the verdict's to
#                             1.5 t_c, C10) must stay bounded (docs/cli.md, "Clearing times"):
#                             --tc 1e6 on ieee9_mixed bus5 (no exit) ran for hours


def check_t_clear(t_clear, what: str = "t_c") -> float:
    """``t_clear`` as a float in [0, T_CLEAR_MAX], or a ParameterError naming the value."""
    try:
        t = float(t_clear)
    except (TypeError, ValueError):
        raise ParameterError(f"{what} must be a number of seconds, got {t_clear}") from None
    if not (np.isfinite(t) and t >= 0):
        raise ParameterError(f"{what} must be finite and >= 0 s, got {t_clear}")
    if t > T_CLEAR_MAX:
        raise ParameterError(f"{what} = {t:g} s exceeds {T_CLEAR_MAX:g} s, the longest "
                             f"clearing time energyfn integrates (a fault held that long is "
                             f"no transient-stability question)")
    return t


@dataclass(frozen=True)
class SimOptions:
    rtol: float | None = None       # None: 1e-8 up to TIGHT_TOL_MAX_N inverters, else 1e-6
    atol: float | None = None       # None: 1e-10 up to TIGHT_TOL_MAX_N inverters, else 1e-8
    chunk: float = 0.5              # first post-fault chunk (s); slip checks between chunks
    chunk_growth: float = 2.0       # later chunks grow geometrically (fewer integrator calls)
    max_chunk: float = 8.0
    points_per_chunk: int = 100
    fault_points: int = 50
    stop_on_slip: bool = True
    slip_angle: float = 2 * np.pi   # |delta - delta^s| beyond which a run has slipped a pole
    #                                 (a swing past pi that turns back is not a slip)
    extend: float = 4.0             # a run still decaying at t_end goes on up to extend*t_end
    #                                 (the verdict's runs; energyfn.simulate and the simulate
    #                                 command integrate t_end exactly: extend=1)
    settle_tol: float = 1e-4        # |omega| below which a run counts as settled
    settle_angle: float = 1e-3      # |delta - delta^s| below which a run counts as settled
    stop_on_settle: bool = True     # end a run early once a whole chunk has settled
    max_num_steps: int = 200000
    linear_solver: str | None = None    # IDAS's (LINEAR_SOLVERS); None: chosen by size

    def __post_init__(self):
        for k in ("rtol", "atol", "chunk", "max_chunk", "settle_tol", "settle_angle",
                  "slip_angle"):
            v = getattr(self, k)
            if v is None and k in ("rtol", "atol"):
                continue
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ParameterError(f"SimOptions.{k} must be a finite number > 0, got {v!r}")
        if not (self.chunk_growth >= 1 and self.extend >= 1):
            raise ParameterError("SimOptions.chunk_growth and .extend must be >= 1")
        for k in ("points_per_chunk", "fault_points", "max_num_steps"):
            if int(getattr(self, k)) < 1:
                raise ParameterError(f"SimOptions.{k} must be >= 1")
        if self.linear_solver is not None and self.linear_solver not in LINEAR_SOLVERS:
            raise ParameterError(f"SimOptions.linear_solver must be one of {one_of(LINEAR_SOLVERS)}, "
                                 f"got {self.linear_solver!r}")


def resolve_tolerances(o: SimOptions, N: int) -> SimOptions:
    """Fill tolerances left at None: IDAS rtol/atol 1e-8/1e-10 up to TIGHT_TOL_MAX_N
    inverters (the reference of the soundness audit), 1e-6/1e-8 above. Measured at 200
    inverters on a 2 s post-fault segment: 6,025 steps at 1e-8, 2,682 at 1e-6, states
    within 1.4e-5 of each other (docs/method.md C13)."""
    tight = N <= TIGHT_TOL_MAX_N
    ls = o.linear_solver or ("csparse" if N >= SPARSE_LU_MIN_N else "qr")
    rtol, atol = IDAS_TIGHT if tight else IDAS_LOOSE
    return replace(o, rtol=o.rtol if o.rtol is not None else rtol,
                   atol=o.atol if o.atol is not None else atol,
                   linear_solver=ls)


def chunks(total: float, o: SimOptions):
    """Post-fault chunk lengths: o.chunk twice, then growing geometrically to o.max_chunk
    (a generator: a horizon of 1e9 s costs nothing until it is integrated)."""
    T, done, k = o.chunk, 0.0, 0
    while done < total - SAME_INSTANT:
        step = min(T, total - done)
        yield step
        done += step
        k += 1
        if k >= 2:
            T = min(T * o.chunk_growth, o.max_chunk)
