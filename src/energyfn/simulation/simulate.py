"""Time-domain simulation with CasADi's IDAS, switching exactly at the known fault times.

Two formulations of the same system:

* ``"reduced"``: the Kron-reduced ODE (20), one reduced network per segment (pre-fault,
  fault-on, post-fault) — the model the energy function speaks of;
* ``"network"``: the full-network DAE, every non-source bus voltage an algebraic variable,
  the network equations sparse (no Kron reduction), the PLL written with its integrator
  state xi (omega_L = xi + K_P u_q, xi' = K_I u_q). With ``pll="paper"`` (eq. 10) omega_L
  is kept continuous at a switch (xi is re-initialised); with ``pll="pi"`` the PI
  integrator state xi is continuous and omega_L jumps by K_P*du_q;
* ``"auto"``: the network DAE where it is faster (large grids, :func:`default_formulation`),
  else the reduced ODE.

CasADi's IDAS zero-crossing events are silently ignored in casadi 3.8.2, so nothing relies on
them: each segment is its own integrator call (time is normalised, the segment length is a
parameter, so one integrator object serves every segment and every t_c), and an unstable
run is stopped between chunks once an angle has slipped (|delta - delta^s| > pi).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field, replace
from enum import Enum, StrEnum

import casadi as ca
import numpy as np
from scipy import sparse
from scipy.sparse import linalg as spla

from ..tolerances import DAE_SEGMENT_TOL, IDAS_LOOSE, IDAS_TIGHT, REACHED_TIME, SAME_INSTANT
from ..analysis.energy import EnergyFunction, energy_function
from ..analysis.equilibria import Equilibrium, find_sep, solve_equilibrium
from ..errors import ConvergenceError, NumericalError, ParameterError, in_words, one_of
from ..data.faults import BusFault, Fault, LineOutage, SlackVoltageSag
from ..model.limits import check_operating_point, limiter_record
from ..model import coi as coi_rule
from ..model.model import Model, lru_memo
from ..data.contingencies import fault_by_name
from ..network.reduction import build_ybus, post_fault_fault, reduce
from .switching import LimiterTrace, switched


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


NETWORK_DENSITY = 0.03      # formulation "auto": the full-network DAE when the network has
#                             fewer buses than this times N^2 (N devices), else the reduced ODE
#                             (warm 10 s runs, reduced / network: ACTIVSg2000, N 393, 2,293
#                             buses 10.3 / 3.6 s; synthetic 50-200 inverters 0.62 / 0.43 to
#                             3.26 / 1.44 s; ieee118_mixed, N 53, 165 buses 0.12 / 0.14 s;
#                             ACTIVSg500, N 55, 542 buses 0.15 / 0.62 s)


def default_formulation(model: Model) -> str:
    """The formulation a plain simulation uses: the reduced ODE (20), or at scale the sparse
    full-network DAE where it is faster (NETWORK_DENSITY); the reduced one whenever the
    network DAE does not model the case (limiters)."""
    if model.switching or model.N <= EXPAND_MAX_N:
        return "reduced"
    return "network" if model.case.network.n_bus < NETWORK_DENSITY * model.N ** 2 else "reduced"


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


# --------------------------------------------------------------------------------------
# scenario: the segments of a fault
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """Parameters and network vectors of the fault-on and post-fault segments."""

    fault: Fault
    p_fault: np.ndarray
    net_fault: np.ndarray
    p_post: np.ndarray
    net_post: np.ndarray
    sep_pre: Equilibrium
    sep_post: Equilibrium           # with post_sep != "stable": the angle reference only
    # "stable"; "absent" (no post-fault equilibrium found: sep_post is the pre-fault SEP) or
    # "unstable" (sep_post is the unstable post-fault equilibrium): scenario(post_fault="any")
    post_sep: str = "stable"


def resolve_fault(model: Model, fault: Fault | str) -> Fault:
    """A fault object, the name of one of the case's faults, or a contingency name as
    ``energyfn screen`` gives them (``bus7``, ``fault4_trip4-5``, ``bus7:z=0.01j``)."""
    if isinstance(fault, str):
        faults = model.case.faults
        if fault in faults:
            return faults[fault]
        named = fault_by_name(model.case, fault)
        if named is None:
            raise ParameterError(f"{model.case.file}: unknown fault {fault!r}; the case "
                                 f"defines {in_words(sorted(faults)) or 'none'}, and any busN, "
                                 f"faultN_tripA-B (optionally :z=0.01j) works")
        return named
    return fault


POST_FAULT = ("stable", "any")


def scenario(model: Model, fault: Fault | str, sep: Equilibrium | None = None, *,
             post_fault: str = "stable") -> Scenario:
    """The fault (an object or a case fault's name) turned into segment parameters; the
    post-fault SEP included. ``post_fault="stable"`` (every verdict) refuses a fault-and-
    trip whose post-fault equilibrium is absent or not small-signal stable; ``"any"`` (a
    plain simulation) returns it with ``post_sep`` saying which."""
    if post_fault not in POST_FAULT:
        raise ParameterError(f"post_fault must be one of {one_of(POST_FAULT)}, got "
                             f"{post_fault!r}")
    fault = resolve_fault(model, fault)
    if not isinstance(fault, (SlackVoltageSag, BusFault, LineOutage)):
        raise ParameterError(f"unknown fault object of type {type(fault).__name__}: use a "
                             f"SlackVoltageSag, BusFault or LineOutage, or a fault's name")
    sep = sep or find_sep(model)
    p = sep.p
    p_fault = p.copy()
    if isinstance(fault, SlackVoltageSag):
        if fault.U_fault < 0:
            raise ParameterError(f"slack voltage during the fault must be >= 0, got {fault.U_fault}")
        p_fault[model.param_index("slack.U")] = fault.U_fault
    net_fault = reduce(model.case, fault).vector()
    post = post_fault_fault(fault)
    net_post = sep.net if post is None else reduce(model.case, post).vector()
    sep_post, status = sep, "stable"
    if post is not None:
        sp = solve_equilibrium(model, sep.delta, sep.iref, p, net_post)
        status = "absent" if sp is None else "unstable" if sp.type > 0 else "stable"
        if status != "stable" and post_fault == "stable":
            raise ConvergenceError(_post_sep_words(fault, status, sp) + (
                ": the post-fault network cannot carry the pre-fault operating point"
                if sp is None else "") + "; energyfn simulate runs it anyway")
        sep_post = sep if sp is None else sp
    check_operating_point(model, sep, "the pre-fault operating point")
    if sep_post is not sep and status == "stable":
        check_operating_point(model, sep_post,
                              f"the post-fault equilibrium after {in_words(fault)}")
    return Scenario(fault, p_fault, net_fault, p, net_post, sep, sep_post, status)


def _post_sep_words(fault, status: str, sp) -> str:
    """What is wrong with the post-fault equilibrium of ``fault``, in words."""
    if status == "absent":
        return f"no post-fault equilibrium after {in_words(fault)}"
    re_max = float(np.max(sp.eigenvalues.real))
    return (f"the post-fault equilibrium after {in_words(fault)} is not small-signal stable "
            f"(largest eigenvalue real part {re_max:.3g} 1/s)")


# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Trajectory:
    t: np.ndarray
    x: np.ndarray                     # (len(t), nx)
    state_names: tuple[str, ...]
    t_clear: float
    fault: Fault
    outcome: Outcome
    status: RunStatus
    message: str
    formulation: str
    V: np.ndarray | None = None       # energy along the trajectory (post-fault V)
    lambda_min: np.ndarray | None = None   # Omega margin lambda_min(M(delta(t)))
    r_max: np.ndarray | None = None
    omega_L_norm: np.ndarray | None = None
    i_clear: int = 0                  # index of the first post-fault sample (t = t_c)
    extra: dict = field(default_factory=dict)

    def state(self, name: str) -> np.ndarray:
        return self.x[:, self.state_names.index(name)]

    @property
    def x_clear(self) -> np.ndarray:
        return self.x[self.i_clear]

    @property
    def reached_clear(self) -> bool:
        """False when the run ended (slipped) before t_c."""
        return bool(self.t[self.i_clear] >= self.t_clear - REACHED_TIME)

    @property
    def V_clear(self) -> float | None:
        """V at t_c; None without energy, or when the run ended (slipped) before t_c."""
        if self.V is None or not self.reached_clear:
            return None
        return float(self.V[self.i_clear])

    def to_csv(self, path) -> None:
        cols = ["t", *self.state_names]
        data = [self.t, *self.x.T]
        for name, arr in (("V", self.V), ("lambda_min", self.lambda_min), ("r_max", self.r_max),
                          ("omega_L_norm", self.omega_L_norm)):
            if arr is not None:
                cols.append(name)
                data.append(arr)
        from ..outputs import write_atomic

        def write(fh):
            w = csv.writer(fh)
            w.writerow(cols)
            for row in zip(*data):
                w.writerow([f"{v:.12g}" for v in row])

        write_atomic(path, write)


# --------------------------------------------------------------------------------------
class Simulator:
    """Integrators of one model, built once and reused for every segment, t_c and fault."""

    def __init__(self, model: Model, formulation: str = "reduced", pll: str = "paper",
                 options: SimOptions | None = None):
        if formulation not in ("reduced", "network", "auto"):
            raise ParameterError(f"formulation must be 'reduced', 'network' or 'auto', got "
                                 f"{formulation!r}")
        if pll not in ("paper", "pi"):
            raise ParameterError(f"pll must be 'paper' (eq. 10) or 'pi', got {pll!r}")
        if formulation == "auto":
            formulation = "network" if pll == "pi" else default_formulation(model)
        if formulation == "reduced" and pll == "pi":
            raise ParameterError("the PI-form PLL is available with formulation='network'")
        if formulation == "network" and model.switching:
            raise ParameterError("current limiters (docs/method.md C20, C21) are modelled in "
                                 "the reduced formulation only")
        self.model = model
        self.formulation = formulation
        self.pll = pll
        o = options or SimOptions()
        if formulation == "network" and o.linear_solver is None:
            o = replace(o, linear_solver="csparse")   # the DAE's size is the network's
        self.opt = resolve_tolerances(o, model.N)
        # integrators live in the model's memo: every Simulator (and every with_params copy)
        # with the same options reuses them
        o = self.opt
        self._cache = model.memo.setdefault(("integrators", o.rtol, o.atol, o.max_num_steps,
                                             o.linear_solver), {})
        if formulation == "network":
            # the DAE holds the case's full network: keyed on it too (with_case copies share
            # the memo), LRU-bounded
            key = (o.rtol, o.atol, o.max_num_steps, o.linear_solver, model.net0.tobytes())
            self._dae = lru_memo(model.memo, "network_dae", key, lambda: _NetworkDAE(model), 8)

    # reduced ODE ------------------------------------------------------------------
    def reduced_integrator(self, K: int, mode: tuple | None = None):
        """The IDAS integrator of the reduced ODE (20) with K outputs on [0, 1]; with
        limiters, of one limiter ``mode`` (the unlimited equations while every limiter is
        idle, C20). Its parameter is [T, p, iref, net] (the time scale T first); built once
        per (K, mode) and shared through the model's memo. Public for the sensitivities
        (design), which differentiate through it."""
        key = ("reduced", K, mode)
        if key not in self._cache:
            m = self.model
            idle = mode is not None and not any(mode)
            fn = m.f if mode is None else m.f_mode(mode)
            x = m.sym.x
            P = ca.MX.sym("P", m.layout.n_packed(m.net0.size))
            T, p, iref, net = m.layout.unpack(P)
            # inlined, not a call node: IDAS's Jacobian is then the symbolic one (4 ms at
            # 200 inverters) instead of 400 AD sweeps through the call (250 ms); 10 s
            # simulation at 200 inverters 38 s -> see benchmarks/bench_scale.py
            ode = T * fn.call([x, p, iref, net], True, False)[0]
            grid = np.linspace(0, 1, K + 1)[1:].tolist()
            self._cache[key] = ca.integrator(
                f"F{K}", "idas", {"x": x, "p": P, "ode": ode}, 0.0, grid,
                {"abstol": self.opt.atol, "reltol": self.opt.rtol,
                 # a limiting mode is integrated in blocks of <= 0.1 s: past this many
                 # steps it is a wrong (singular) mode, walked instead (switching._block)
                 "max_num_steps": self.opt.max_num_steps if idle or not m.switching else
                 min(self.opt.max_num_steps, LIMITED_MAX_STEPS),
                 "linear_solver": self.opt.linear_solver,
                 "expand": m.N <= EXPAND_MAX_N})
        return self._cache[key]

    def integrate(self, x0, T: float, p, iref, net, K: int, mode=None,
                  trace: LimiterTrace | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Integrate one segment of length T from x0 with K output points (reduced ODE).

        With current limiters (docs/method.md C20) each limiter mode is integrated with its
        own equations, and every switch is located and restarted from: the outputs then
        hold the switching instants too (the K grid points, plus one sample per switch).
        ``mode``: the limiters' mode at x0 (None: the one ``trace``'s last segment ended
        in, if it ended at x0, else found from the state). ``trace``
        (:class:`switching.LimiterTrace`): the chain of segments this one continues, updated
        with this segment's end mode (and outputs' modes when its log is a list)."""
        if self.formulation != "reduced":
            raise ParameterError("Simulator.integrate integrates the reduced ODE (20); this "
                                 "simulator is the full-network DAE's (use run, or "
                                 "formulation='reduced')")
        if self.model.switching:
            return switched(self, x0, T, p, iref, net, K, mode, trace)
        return self.integrate_mode(x0, T, p, iref, net, K)

    def integrate_mode(self, x0, T: float, p, iref, net, K: int
                       ) -> tuple[np.ndarray, np.ndarray]:
        """One segment of length T from x0, K outputs (times, states), in the one limiter
        mode that ``p`` carries (no switch is looked for: :func:`switching.switched` does
        that, calling this per mode). An IDAS failure or non-finite states raise
        NumericalError."""
        m = self.model
        F = self.reduced_integrator(K, tuple(bool(v) for v in p[m.sl_mode]) if m.switching
                                     else None)
        pv = m.layout.pack(T, p, iref, net)
        try:
            xf = np.asarray(F(x0=x0, p=pv)["xf"])
        except RuntimeError as exc:
            raise NumericalError(f"IDAS failed: {str(exc).splitlines()[-1]}") from None
        if not np.all(np.isfinite(xf)):
            raise NumericalError("IDAS returned non-finite states")
        return np.linspace(0, T, K + 1)[1:], xf.T

    def _fault_on(self, sc: Scenario, t_clear: float, ts: list, xs: list,
                  trace: LimiterTrace):
        """The fault-on segment from the pre-fault SEP (appended to ts, xs): one call for a
        fault shorter than a post-fault chunk (as always), else in chunks that stop once an
        angle has slipped (a fault of 1e6 s is one IDAS call no more). Returns (x(t_c) or
        the last state, slipped)."""
        o, iref, x = self.opt, sc.sep_pre.iref, sc.sep_pre.x.copy()
        t0 = 0.0
        for T in ([t_clear] if t_clear <= o.chunk else chunks(t_clear, o)):
            if T <= 0:
                break
            tt, xx = self.integrate(x, T, sc.p_fault, iref, sc.net_fault, o.fault_points,
                                    trace=trace)
            ts.append(t0 + tt)
            xs.append(xx)
            x, t0 = xx[-1], t0 + T
            if o.stop_on_slip and _slipped(xx, sc.sep_post, self.model.N, o) and t0 < t_clear:
                return x, True
        return x, False

    # whole run ---------------------------------------------------------------------
    def segment(self, sc: Scenario, phase: str, x0, T: float, K: int,
                trace: LimiterTrace | None = None) -> tuple[np.ndarray, np.ndarray]:
        """One segment of length T of the fault-on (``phase="fault"``) or post-fault
        (``"post"``) system of ``sc`` from the model state x0, K outputs: :meth:`integrate`
        in the reduced formulation; in the network one the full-network DAE, its network
        voltages made consistent with x0 first (the paper's PLL: omega_L continuous).
        ``trace``: the chain this segment continues (limiters, :meth:`integrate`)."""
        if phase not in ("fault", "post"):
            raise ParameterError(f"phase must be 'fault' or 'post', got {phase!r}")
        if self.formulation == "network":
            return _dae_segment(self._dae, self, sc, phase, x0, T, K)
        p, net = (sc.p_fault, sc.net_fault) if phase == "fault" else (sc.p_post, sc.net_post)
        return self.integrate(x0, T, p, sc.sep_pre.iref, net, K, trace=trace)

    def run(self, sc: Scenario, t_clear: float, t_end: float = 30.0,
            energy: EnergyFunction | None = None, with_energy: bool = True) -> Trajectory:
        t_clear = check_t_clear(t_clear, "t_clear")
        if not (np.isfinite(t_end) and t_end > t_clear):
            raise ParameterError(f"t_end = {t_end:g} s must be finite and exceed t_c = "
                                 f"{t_clear:g} s")
        if self.formulation == "network":
            return self._dae.run(self, sc, t_clear, t_end, energy, with_energy)
        m, o = self.model, self.opt
        iref = sc.sep_pre.iref
        ts = [np.array([0.0])]
        xs = [sc.sep_pre.x[None, :]]
        x = sc.sep_pre.x.copy()
        status, msg = RunStatus.success, ""
        trace = LimiterTrace(log=[np.zeros(m.n_modes, bool)] if m.switching else None)
        try:
            x, slip_on = self._fault_on(sc, t_clear, ts, xs, trace)
            i_clear = sum(a.size for a in ts) - 1
            if slip_on:
                return _finish(self, sc, np.concatenate(ts), np.vstack(xs), t_clear, i_clear,
                               status, "an angle slipped by more than the slip angle during "
                               f"the fault, before t_c = {t_clear:g} s", True, energy,
                               with_energy, "reduced", modes=trace.log)
            state = {"x": x}
            trace.last = None           # at clearing the limiters' mode is found afresh (C20)

            def step(T):
                tt, xx = self.integrate(state["x"], T, sc.p_post, iref, sc.net_post,
                                        o.points_per_chunk, trace=trace)
                state["x"] = xx[-1]
                return tt, xx

            slipped, settled = post_fault_loop(step, ts, xs, t_clear, t_end, o, sc.sep_post,
                                               m.N)
        except NumericalError as exc:
            status, msg = RunStatus.failed, str(exc)
            i_clear = 0
            slipped = settled = False
        t = np.concatenate(ts)
        X = np.vstack(xs)
        return _finish(self, sc, t, X, t_clear, i_clear, status, msg, slipped, energy,
                       with_energy, "reduced", settled_early=settled, t_end=t_end,
                       modes=trace.log)




def segment_simulator(sim: Simulator) -> Simulator:
    """The simulator of the verdict's segments (the fault-on trajectory, the confirming
    runs): the full-network DAE where a plain simulation uses it (large grids: ACTIVSg2000's
    runs 2.9x faster than the reduced ODE), at DAE_SEGMENT_TOL or tighter; else ``sim``
    itself (and always with current limiters, which the reduced ODE models)."""
    m = sim.model
    if sim.formulation != "reduced" or m.switching or sim.pll != "paper" or \
            default_formulation(m) != "network":
        return sim
    o = sim.opt
    return Simulator(m, "network", options=replace(
        o, linear_solver=None, rtol=min(o.rtol, DAE_SEGMENT_TOL[0]),
        atol=min(o.atol, DAE_SEGMENT_TOL[1])))


def post_fault_loop(step, ts: list, xs: list, t_clear: float, t_end: float, o: SimOptions,
                    sep: Equilibrium, N: int) -> tuple[bool, bool]:
    """Post-fault chunks from t_c to t_end (appending to ts, xs), stopping early on a slip or
    once settled; a run still decaying at t_end goes on up to o.extend * t_end (slow modes,
    small damping). ``step(T)`` integrates one chunk of length T. Returns (slipped, settled)."""
    t0 = t_clear

    def advance(T):
        """One chunk; True once the run has slipped or settled."""
        nonlocal t0
        tt, xx = step(T)
        ts.append(t0 + tt)
        xs.append(xx)
        t0 += T
        slip = bool(o.stop_on_slip and _slipped(xx, sep, N, o))
        return slip, bool(not slip and o.stop_on_settle and _settled(xx, sep, N, o))

    for T in chunks(t_end - t_clear, o):
        slipped, settled = advance(T)
        if slipped or settled:
            return slipped, settled
    slipped = settled = False
    while not (slipped or settled) and t0 < o.extend * t_end - REACHED_TIME and \
            _decaying(np.concatenate(ts), np.vstack(xs), N, t_clear, sep.x[N:]):
        slipped, settled = advance(min(o.max_chunk, o.extend * t_end - t0))
    return slipped, settled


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


def _slipped(xx, sep, N, o) -> bool:
    return bool(np.any(np.abs(xx[:, :N] - sep.delta) > o.slip_angle))


def _decaying(t, X, N, t_clear, w_s, ratio: float = 0.98) -> bool:
    """The peak |omega - omega_s| of the last fifth of the post-fault run is below ``ratio``
    times the peak of the fifth before it (a slow but real decay, not a sustained
    oscillation); omega_s: the SEP's frequencies (0 with an infinite bus; docs/method.md C19)."""
    post = t >= t_clear
    t, X = t[post], X[post]
    T = t[-1] - t[0]
    w = np.abs(X[:, N:] - w_s).max(axis=1)
    last = t >= t[-1] - 0.2 * T
    prev = (t >= t[-1] - 0.4 * T) & ~last
    return bool(np.any(prev) and w[last].max() < ratio * w[prev].max())


def _settled(xx, sep, N, o) -> bool:
    """Every sample of a chunk within settle tolerances of the SEP."""
    return bool(np.max(np.abs(xx[:, N:] - sep.x[N:])) < o.settle_tol
                and np.max(np.abs(xx[:, :N] - sep.delta)) < o.settle_angle)


def _horizon_note(sc, t, t_end, settled, slipped) -> str:
    """What the horizon did: extended past t_end (and why), or reached while still moving."""
    if t_end is None or settled or slipped or t.size == 0:
        return ""
    sigma = -float(np.max(sc.sep_post.eigenvalues.real))
    why = f"slowest mode of the post-fault SEP sigma = {sigma:.3g} 1/s (1/sigma = " \
          f"{1 / sigma:.3g} s)" if sigma > 0 else "no decaying mode"
    if t[-1] > t_end + REACHED_TIME:
        return f"extended to {t[-1]:.3g} s: still decaying at t_end = {t_end:g} s; {why}"
    return f"still decaying at t_end = {t_end:g} s ({why}): a longer horizon shows it settle"


def _finish(sim, sc, t, X, t_clear, i_clear, status, msg, slipped_early, energy, with_energy,
            formulation, extra=None, settled_early=False, t_end=None,
            modes: list | None = None) -> Trajectory:
    """The Trajectory of a run: its outcome, message and energy data; ``modes``: the
    limiters' mode at every output (the run's LimiterTrace log)."""
    m, o = sim.model, sim.opt
    if m.switching and status == RunStatus.success:
        log = modes
        M = np.array(log) if log is not None and len(log) == t.size else None
        try:
            extra = dict(extra or {}, limiter=limiter_record(m, sc, t, X, i_clear, M))
        except NumericalError as exc:
            status, msg = RunStatus.failed, str(exc)
    if status != RunStatus.success:
        outcome = Outcome.integration_failed
    elif sc.post_sep != "stable":
        # no stable post-fault SEP to classify against: the run says what it did
        outcome = Outcome.no_post_fault_sep if sc.post_sep == "absent" else \
            Outcome.post_fault_sep_unstable
    elif settled_early:
        outcome = Outcome.returned_to_sep
    else:
        outcome = classify(m, sc.sep_post, t, X, status, slipped_early, o)
    V = lam = rmax = wn = None
    if with_energy and status == RunStatus.success and sc.post_sep == "stable":
        E = energy or energy_function(m, sc.sep_post)   # (the tef without an infinite bus, C23)
        V, lam, rmax = energy_along(E, X)
        wn = np.linalg.norm(X[:, m.sl_wL], axis=1) if m.n else np.zeros(t.size)
    note = "" if status != RunStatus.success or outcome in (
        Outcome.pole_slip, Outcome.no_slip_undamped, Outcome.no_post_fault_sep,
        Outcome.post_fault_sep_unstable) else \
        _horizon_note(sc, t, t_end, settled_early, slipped_early)
    if sc.post_sep != "stable":
        extra = dict(extra or {}, max_angle_deg=_excursion_deg(m, sc, X))
        msg = _no_sep_message(sc, t, X, extra["max_angle_deg"], msg, o)
    if not msg:
        msg = {Outcome.returned_to_sep: "returned to the post-fault SEP",
               Outcome.other_equilibrium: "settled at another equilibrium (e.g. shifted by 2 pi)",
               Outcome.pole_slip: "an angle slipped by more than the slip angle (2 pi)",
               Outcome.sustained_oscillation: "no convergence within the horizon",
               Outcome.integration_failed: "integration failed",
               Outcome.no_slip_undamped: "no angle slipped within the horizon; the post-fault "
               "SEP is undamped (marginal), so the run never settles: stable by simulation, "
               "not a proof",
               Outcome.no_post_fault_sep: "no post-fault equilibrium",
               Outcome.post_fault_sep_unstable: "the post-fault equilibrium is not "
               "small-signal stable"}[outcome]
    msg = f"{msg}; {note}" if note else msg
    return Trajectory(t=t, x=X, state_names=m.state_names, t_clear=t_clear, fault=sc.fault,
                      outcome=outcome, status=status, message=msg, formulation=formulation,
                      V=V, lambda_min=lam, r_max=rmax, omega_L_norm=wn, i_clear=i_clear,
                      extra=extra or {})


def _excursion_deg(m: Model, sc: Scenario, X: np.ndarray) -> float:
    """The largest angle excursion (degrees) from the angle reference of ``sc``."""
    return float(np.degrees(np.max(np.abs(X[:, :m.N] - sc.sep_post.delta))))


def _no_sep_message(sc: Scenario, t, X, deg: float, msg: str, o: SimOptions) -> str:
    """A run without a stable post-fault SEP: what is wrong with it, and what the run did
    (its angle excursion, a slip) beside any failure message."""
    ref = "the pre-fault SEP" if sc.post_sep == "absent" else "the unstable equilibrium"
    slipped = bool(np.any(np.abs(X[:, :sc.sep_post.delta.size] - sc.sep_post.delta)
                          > o.slip_angle))
    did = (f"run anyway from the pre-fault SEP to t = {t[-1]:.4g} s: largest angle "
           f"excursion {deg:.1f} deg from {ref}"
           + (f", beyond the slip angle ({np.degrees(o.slip_angle):g} deg)" if slipped else ""))
    return "; ".join(x for x in (_post_sep_words(sc.fault, sc.post_sep, sc.sep_post), did, msg)
                     if x)


def energy_along(E: EnergyFunction, X: np.ndarray, with_rmax: bool = True):
    """V, lambda_min(M) and r_max (None unless ``with_rmax``) at every row of X, evaluated by
    mapped calls (Model.many)."""
    K = X.shape[0]
    b = E.bound
    m = E.model
    V = m.many(E.fns.V, X, *b)[0][:, 0, 0]
    if m.n == 0:
        return V, np.full(K, np.inf), np.zeros(K)
    if with_rmax:
        Ms, Gs = m.many(E.fns.omega, X, *b)[:2]
    else:
        # M(delta) alone (the fault-on trajectory: 0.6 against 1.5 ms per 200 points on
        # ieee14_mixed, the same matrices)
        Ms = m.many(E.fns.M_delta, X[:, :m.N], *b)[0]
    # a non-finite M has no eigenvalues: NaN there (LAPACK may answer 0 for a NaN matrix)
    ok = np.isfinite(Ms).all(axis=(1, 2))
    Ms = np.where(ok[:, None, None], Ms, 0.0)
    lam = np.where(ok, np.linalg.eigvalsh((Ms + Ms.transpose(0, 2, 1)) / 2)[:, 0], np.nan)
    if not with_rmax:
        return V, lam, None
    Gs = Gs[:, :, 0].T
    gn = np.linalg.norm(Gs, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rmax = np.where(lam > 0, 2 * gn / lam, np.inf)
    rmax = np.where(gn == 0, 0.0, rmax)
    return V, lam, rmax


def classify(model: Model, sep: Equilibrium, t, X, status, slipped_early, o: SimOptions) -> Outcome:
    """Outcome of a run (docs/method.md, Simulation): slip, return to the SEP, another equilibrium, or none."""
    if status != RunStatus.success:
        return Outcome.integration_failed
    N = model.N
    if slipped_early:
        return Outcome.pole_slip
    dev = X[:, :N] - sep.delta
    slipped = bool(np.any(np.abs(dev) > o.slip_angle))
    if sep.marginal and not slipped:
        return Outcome.no_slip_undamped
    w_end = np.abs(X[t >= t[-1] - 0.2 * (t[-1] - t[0]), N:] - sep.x[N:]).max()
    settled = w_end < o.settle_tol
    decaying = _decaying(t, X, N, t[0], sep.x[N:])
    if settled or decaying:
        # converging: to the SEP itself, or to another equilibrium (e.g. a 2 pi shifted copy)
        if np.all(np.abs(dev[-1]) < 0.5):
            return Outcome.returned_to_sep
        return Outcome.other_equilibrium
    return Outcome.pole_slip if slipped else Outcome.sustained_oscillation


# --------------------------------------------------------------------------------------
# full-network DAE
# --------------------------------------------------------------------------------------
class _NetworkDAE:
    """Full-network DAE: bus voltages algebraic, GFM/slack voltages imposed by the states.

    Differential states s = [delta_L, delta_M, xi_L, omega_M]; algebraic z = [Re u, Im u] at
    the free buses (all buses but the GFM and slack buses). The network equations are kept
    sparse (no Kron reduction): the segment's Y-bus enters as its nonzeros on a fixed
    pattern (the pre-fault Y-bus and its diagonal; a line trip zeroes entries, a fault
    changes the diagonal), so one integrator serves every network variant and IDAS's
    Jacobian has the network's sparsity. A grounded bus (bolted fault) keeps its equation
    slot with u = 0 (a mask parameter). (SX up to EXPAND_MAX_N devices, MX above.)
    """

    def __init__(self, model: Model):
        self.model = model
        full = build_ybus(model.case)
        nb = full.Y.shape[0]
        n, m = model.n, model.m
        self.nb = nb
        self.gfl_idx = full.alpha[:n]
        self.gfm_idx = full.alpha[n:n + m]
        self.sl_idx = int(full.alpha[-1])
        fixed = np.zeros(nb, bool)
        fixed[self.gfm_idx] = True
        fixed[self.sl_idx] = True
        self.free = _fill_reducing(full.Y, np.flatnonzero(~fixed))
        pos = np.full(nb, -1)
        pos[self.free] = np.arange(self.free.size)
        self.gfl_pos = pos[self.gfl_idx]
        pat = (abs(full.Y) + sparse.identity(nb, format="csc")).tocsc()
        pat.sort_indices()
        self.pattern = ca.Sparsity(nb, nb, pat.indptr.tolist(), pat.indices.tolist())
        coo = pat.tocoo()           # csc order: column-major, rows sorted
        order = np.lexsort((coo.row, coo.col))
        self._rows, self._cols = coo.row[order], coo.col[order]
        self._cache: dict = {}

    def network_params(self, fault: Fault | None) -> np.ndarray:
        """[Re Y nonzeros, Im Y nonzeros, grounded mask] of the network with ``fault``
        (built once per fault: a CCT bisection runs the same three networks every time)."""
        key = None if isinstance(fault, SlackVoltageSag) else fault
        return lru_memo(self._cache, "network_params", key, lambda: self._network_params(key),
                        16)

    def _network_params(self, fault: Fault | None) -> np.ndarray:
        full = build_ybus(self.model.case, fault)
        Y = full.Y.tocsr()
        vals = np.asarray(Y[self._rows, self._cols]).ravel()
        if not np.isclose(np.abs(vals).sum(), abs(Y).sum(), rtol=1e-12, atol=0):
            raise NumericalError(f"{in_words(fault)}: the network has a branch the pre-fault network "
                                 "has not; the full-network DAE keeps the pre-fault pattern")
        mask = np.zeros(self.nb)
        mask[full.grounded] = 1.0
        return np.concatenate([vals.real, vals.imag, mask])

    def _integrator(self, sim: Simulator, K: int):
        if K in self._cache:
            return self._cache[K]
        m = self.model
        n, M, N, nb = m.n, m.m, m.N, self.nb
        nf, nz = self.free.size, self.pattern.nnz()

        # SX up to EXPAND_MAX_N devices; above, MX: a few sparse matrix-vector nodes whose
        # cost is the network's nonzeros (ACTIVSg2000 residual 0.38 ms as SX)
        X = ca.SX if N <= EXPAND_MAX_N else ca.MX
        s = X.sym("s", 2 * N)
        z = X.sym("z", 2 * nf)
        L = m.layout
        # [T, p, iref, net] with net = [the pattern's values (2 nz), the grounded mask (nb)]
        P = X.sym("P", L.n_packed(2 * nz + nb))
        T, p, iref, net = L.unpack(P)
        pp = L.split(p)
        Id, Iq = iref[L.iref("I_d")], iref[L.iref("I_q")]
        Yb_sp, src, sign = self._real_pattern()
        Yb = X(Yb_sp, ca.DM(sign) * net[src.tolist()])  # [[G, -B], [B, G]] per bus pair
        mask = net[2 * nz:]
        dL, dM, xi, wM = (s[L.state(k)] for k in ("delta_L", "delta_M", "omega_L",  # xi
                                                  "omega_M"))           # in omega_L's place
        U = pp["U_M"]
        # bus voltages w, interleaved (Re, Im) per bus: free buses from z (same layout), GFM
        # and slack from the states; currents Y u in the same layout
        k, fr, gm = np.arange(nf), self.free, self.gfm_idx
        w = ca.mtimes(_select(2 * nb, 2 * nf, np.r_[2 * fr, 2 * fr + 1], np.r_[2 * k, 2 * k + 1]),
                      z) \
            + ca.mtimes(_select(2 * nb, M, 2 * gm, np.arange(M)), U * ca.cos(dM)) \
            + ca.mtimes(_select(2 * nb, M, 2 * gm + 1, np.arange(M)), U * ca.sin(dM)) \
            + _select(2 * nb, 1, [2 * self.sl_idx], [0]) * pp["U_g"]
        iw = ca.mtimes(Yb, w)
        # the network equations at the free buses, in z's layout: Y u - (GFL current
        # I e^{j delta_L} at its bus), or u = 0 at a grounded bus
        q = self.gfl_pos
        inj = ca.mtimes(_select(2 * nf, n, 2 * q, np.arange(n)), Id * ca.cos(dL) - Iq * ca.sin(dL)) \
            + ca.mtimes(_select(2 * nf, n, 2 * q + 1, np.arange(n)),
                        Id * ca.sin(dL) + Iq * ca.cos(dL))
        mf = ca.mtimes(_select(2 * nf, nb, np.r_[2 * k, 2 * k + 1], np.r_[fr, fr]), mask)
        rows = np.empty(2 * nf, int)
        rows[0::2], rows[1::2] = 2 * fr, 2 * fr + 1
        alg = (1 - mf) * (iw[rows.tolist()] - inj) + mf * z
        u_q = ca.cos(dL) * z[(2 * q + 1).tolist()] - ca.sin(dL) * z[(2 * q).tolist()]
        P_M = U * (ca.cos(dM) * iw[(2 * gm).tolist()] + ca.sin(dM) * iw[(2 * gm + 1).tolist()])
        wL = xi + pp["KP"] * u_q
        ob = m.omega_b
        # angles from the centre of inertia with no infinite bus (C19): the network is
        # the same in any frame, only the angles' rates change
        wc = coi_rule.frequency(pp["J"], wM) if m.coi else 0
        ode = T * ca.vertcat(ob * (wL - wc), ob * (wM - wc), pp["KI"] * u_q,
                             (pp["P_M"] - P_M - pp["D"] * wM) / pp["J"])
        grid = np.linspace(0, 1, K + 1)[1:].tolist()
        F = ca.integrator(f"G{K}", "idas", {"x": s, "z": z, "p": P, "ode": ode, "alg": alg},
                          0.0, grid, {"abstol": sim.opt.atol, "reltol": sim.opt.rtol,
                                      "max_num_steps": sim.opt.max_num_steps,
                                      "linear_solver": sim.opt.linear_solver})
        alg_f = ca.Function("alg", [s, z, P], [alg])
        alg_jac = ca.Function("alg_jac", [s, z, P], [ca.jacobian(alg, z)])
        self._cache[K] = (F, alg_f, alg_jac)
        return self._cache[K]

    def _real_pattern(self):
        """The real form of the pattern, interleaved per bus: each complex nonzero G + jB at
        (r, c) becomes [[G, -B], [B, G]] at rows 2r, 2r+1 and columns 2c, 2c+1. Returns the
        sparsity, and per structural nonzero (CasADi's order) its source in [Re nz, Im nz]
        and its sign."""
        nz, r, c = self._rows.size, self._rows, self._cols
        k = np.arange(nz)
        rows = np.r_[2 * r, 2 * r, 2 * r + 1, 2 * r + 1]
        cols = np.r_[2 * c, 2 * c + 1, 2 * c, 2 * c + 1]
        src = np.r_[k, nz + k, nz + k, k]
        sign = np.r_[np.ones(nz), -np.ones(nz), np.ones(nz), np.ones(nz)]
        A = sparse.csc_matrix((np.arange(4 * nz) + 1.0, (rows, cols)),
                              shape=(2 * self.nb, 2 * self.nb))
        A.sort_indices()
        order = A.data.astype(int) - 1
        sp_ = ca.Sparsity(A.shape[0], A.shape[1], A.indptr.tolist(), A.indices.tolist())
        return sp_, src[order], sign[order]

    def _consistent_z(self, fns, s, P, z0):
        """The algebraic variables consistent with s. The network equations are linear in z:
        one sparse LU solve and at most two refinements, to a residual relative to the
        network's scale (|Y| max |u|: ACTIVSg2000's floor is ~5e-13 at |Y| ~ 3e3), else
        NumericalError."""
        _, alg_f, alg_jac = fns
        z = np.asarray(z0, float).copy()
        if z.size == 0:                     # no free bus (every bus a source)
            return z
        J = alg_jac(s, z, P).sparse().tocsc()
        lu = spla.splu(J)
        for _ in range(3):
            r = np.asarray(alg_f(s, z, P)).ravel()
            scale = 1.0 + np.abs(J.data).max() * (1.0 + np.abs(z).max())
            if np.all(np.isfinite(r)) and np.abs(r).max() <= 1e-14 * scale:
                return z
            z = z - lu.solve(r)
        r = np.asarray(alg_f(s, z, P)).ravel()
        if not (np.all(np.isfinite(r)) and np.abs(r).max() <= 1e-10 * scale):
            raise NumericalError(f"no consistent network voltages (residual "
                                 f"{np.abs(r).max():.2g})")
        return z

    def run(self, sim: Simulator, sc: Scenario, t_clear, t_end, energy, with_energy):
        m, o = self.model, sim.opt
        n, N = m.n, m.N
        iref = sc.sep_pre.iref
        Ypre = self.network_params(None)
        Yfault = self.network_params(sc.fault)
        Ypost = self.network_params(post_fault_fault(sc.fault))
        nf = self.free.size
        KP = sc.p_post[m.layout.param("gfl.KP")]

        def pvec(T, p, Y):
            return m.layout.pack(T, p, iref, Y)

        fns_fault = self._integrator(sim, o.fault_points)
        # initial state: omega_L = 0 at the SEP so xi = -K_P u_q = 0 (u_q = 0)
        x = sc.sep_pre.x
        s = np.array(x, dtype=float)        # xi = omega_L = 0 at the SEP
        wl = m.layout.state("omega_L")      # xi's place in the DAE's states
        z = self._consistent_z(fns_fault, s, pvec(1.0, sc.p_post, Ypre), np.zeros(2 * nf))

        def u_q(sr, zr):
            return _u_q(self, sr, zr)

        def to_x(sr, zr):
            """The model's state x = [delta, omega_L = xi + K_P u_q, omega_M] of DAE states."""
            KPc = KP if sr.ndim == 1 else KP[:, None]
            out = np.array(sr, dtype=float)
            out[wl] = sr[wl] + KPc * u_q(sr, zr)
            return out.T

        def switch(s, z_old, P_new, fns):
            """At a switch: new consistent z; for the paper's PLL keep omega_L continuous."""
            w_before = s[wl] + KP * u_q(s, z_old)
            z_new = self._consistent_z(fns, s, P_new, z_old)
            if sim.pll == "paper" and n:
                s = s.copy()
                s[wl] = w_before - KP * u_q(s, z_new)
            return s, z_new

        ts, xs = [np.array([0.0])], [x[None, :]]
        status, msg, slipped, settled = RunStatus.success, "", False, False
        i_clear = 0
        x_minus = None
        try:
            if t_clear > 0:
                # the fault-on segment as the reduced ODE's: in chunks that stop once an
                # angle has slipped (one call for a fault shorter than a chunk)
                Pf = pvec(1.0, sc.p_fault, Yfault)
                s, z = switch(s, z, Pf, fns_fault)
                t0 = 0.0
                for T in ([t_clear] if t_clear <= o.chunk else chunks(t_clear, o)):
                    Pf = pvec(T, sc.p_fault, Yfault)
                    S, Z = _dae_call(fns_fault[0], s, z, Pf)
                    ts.append(t0 + np.linspace(0, T, o.fault_points + 1)[1:])
                    xs.append(to_x(S, Z))
                    s, z, t0 = S[:, -1], Z[:, -1], t0 + T
                    if o.stop_on_slip and t0 < t_clear - SAME_INSTANT and \
                            _slipped(xs[-1], sc.sep_post, N, o):
                        return _finish(sim, sc, np.concatenate(ts), np.vstack(xs), t_clear,
                                       sum(a.size for a in ts) - 1, status, "an angle slipped "
                                       "by more than the slip angle during the fault, before "
                                       f"t_c = {t_clear:g} s", True, energy, with_energy,
                                       "network")
            i_clear = sum(a.size for a in ts) - 1
            st = {"s": s, "z": z, "first": True}

            def step(T):
                K = o.points_per_chunk
                fns = self._integrator(sim, K)
                Pp = pvec(T, sc.p_post, Ypost)
                if st["first"]:
                    st["s"], st["z"] = switch(st["s"], st["z"], Pp, fns)
                    # the sample at t_c is the post-switch state (for the PI-form PLL omega_L
                    # jumps there; the pre-switch state is kept in extra["x_clear_minus"])
                    st["x_minus"] = xs[-1][-1].copy()
                    xs[-1] = xs[-1].copy()
                    xs[-1][-1] = to_x(st["s"], st["z"])
                    st["first"] = False
                S, Z = _dae_call(fns[0], st["s"], st["z"], Pp)
                st["s"], st["z"] = S[:, -1], Z[:, -1]
                return (np.linspace(0, T, K + 1)[1:],
                        to_x(S, Z))

            slipped, settled = post_fault_loop(step, ts, xs, t_clear, t_end, o, sc.sep_post, N)
            x_minus = st.get("x_minus")
        except NumericalError as exc:
            status, msg = RunStatus.failed, str(exc)
        t = np.concatenate(ts)
        X = np.vstack(xs)
        return _finish(sim, sc, t, X, t_clear, i_clear, status, msg, slipped, energy,
                       with_energy, "network", extra={"x_clear_minus": x_minus if t_clear > 0
                                                      and status == RunStatus.success else None},
                       settled_early=settled, t_end=t_end)


def _dae_segment(dae: _NetworkDAE, sim: Simulator, sc: Scenario, phase: str, x0,
                 T: float, K: int):
    """Simulator.segment in the network formulation (the paper's PLL only: the model
    state x carries omega_L, the DAE xi = omega_L - K_P u_q)."""
    if sim.pll != "paper":
        raise ParameterError("Simulator.segment starts from the model state x: the paper's "
                             "PLL (10) only")
    m = dae.model
    fault = sc.fault if phase == "fault" else post_fault_fault(sc.fault)
    p = sc.p_fault if phase == "fault" else sc.p_post
    fns = dae._integrator(sim, K)
    P = m.layout.pack(T, p, sc.sep_pre.iref, dae.network_params(fault))
    s = np.array(x0, dtype=float)
    z = dae._consistent_z(fns, s, P, np.zeros(2 * dae.free.size))  # z needs delta only
    KP = p[m.layout.param("gfl.KP")]
    wl = m.layout.state("omega_L")          # xi = omega_L - K_P u_q in the DAE's states
    s[wl] -= KP * _u_q(dae, s, z)
    S, Z = _dae_call(fns[0], s, z, P)
    X = np.array(S, dtype=float)
    X[wl] = S[wl] + KP[:, None] * _u_q(dae, S, Z)
    X = X.T
    return np.linspace(0, T, K + 1)[1:], X


def _u_q(dae: _NetworkDAE, sr, zr):
    """u_q of every GFL from DAE states (columns of sr, zr: many samples at once)."""
    n, q = dae.model.n, dae.gfl_pos
    return np.cos(sr[:n]) * zr[2 * q + 1] - np.sin(sr[:n]) * zr[2 * q]


def _dae_call(F, s, z, P) -> tuple[np.ndarray, np.ndarray]:
    """One call of a network-DAE integrator: the differential and algebraic outputs, or
    NumericalError (IDAS failed, or returned non-finite values)."""
    try:
        r = F(x0=s, z0=z, p=P)
    except RuntimeError as exc:
        raise NumericalError(f"IDAS failed: {str(exc).splitlines()[-1]}") from None
    S, Z = np.asarray(r["xf"]), np.asarray(r["zf"])
    if not (np.all(np.isfinite(S)) and np.all(np.isfinite(Z))):
        raise NumericalError("IDAS returned non-finite states")
    return S, Z


def _select(rows: int, cols: int, r, c) -> ca.DM:
    """A sparse 0/1 matrix with ones at (r[k], c[k])."""
    r, c = np.asarray(r, int), np.asarray(c, int)
    return ca.DM(ca.Sparsity.triplet(rows, cols, r.tolist(), c.tolist()), np.ones(r.size))


def _fill_reducing(Y, buses: np.ndarray) -> np.ndarray:
    """``buses`` in a fill-reducing order of the network graph among them (SuperLU's
    minimum degree on the pattern of Y + Y'; structure only, so deterministic). IDAS's
    sparse LU keeps the order it is given: on ACTIVSg2000 the DAE Jacobian's LU fill is
    5.9e6 in file order and 1.1e5 in this one."""
    G = abs(Y[buses][:, buses])
    G = (G + G.T).tocsc()
    G.data[:] = 1.0
    G = (G + sparse.identity(buses.size, format="csc") * (buses.size + 1.0)).tocsc()
    return buses[np.argsort(spla.splu(G, permc_spec="MMD_AT_PLUS_A").perm_c)]


def simulate(model: Model, fault: Fault | str, t_clear: float, t_end: float = 30.0, *,
             formulation: str = "auto", pll: str = "paper", options: SimOptions | None = None,
             sep: Equilibrium | None = None, with_energy: bool = False,
             simulator: Simulator | None = None, energy: str | None = None) -> Trajectory:
    """Simulate ``fault`` applied at t = 0 from the pre-fault SEP and cleared at ``t_clear``.

    ``with_energy=True`` adds V (of the energy function ``energy``, docs/method.md C18;
    None: the default), lambda_min(M) and r_max along the trajectory (costly on large
    systems: only when asked; none without a stable post-fault SEP). A fault-and-trip
    whose post-fault equilibrium is absent or unstable is simulated all the same, with the
    outcome ``no_post_fault_sep`` or ``post_fault_sep_unstable`` (the message gives the
    angle excursion, ``extra["max_angle_deg"]`` its value)."""
    # t_end means what it says here (no extension unless options ask for it); extending a
    # still-decaying run to reach a decision is the verdict's job (cct, validate, confirm)
    sim = simulator or Simulator(model, formulation, pll,
                                 options or SimOptions(extend=1.0))
    # a fault-and-trip without a stable post-fault SEP is run too: its outcome says so
    sc = scenario(model, fault, sep, post_fault="any")
    E = energy_function(model, sc.sep_post, kind=energy) if with_energy and \
        sc.post_sep == "stable" else None
    return sim.run(sc, t_clear, t_end, with_energy=with_energy, energy=E)
