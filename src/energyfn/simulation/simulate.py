"""Time-domain simulation with CasADi's IDAS, switching exactly at the known fault times.

Two formulations of the same system:

* ``"reduced"``: the Kron-reduced ODE (20), one reduced network per segment (pre-fault,
  fault-on, post-fault) — the model the energy function speaks of;
* ``"network"``: the full-network DAE (:mod:`energyfn.simulation.dae`), every non-source
  bus voltage an algebraic variable, the network equations sparse;
* ``"auto"``: the network DAE where it is faster (large grids, :func:`default_formulation`),
  else the reduced ODE.

CasADi's IDAS zero-crossing events are silently ignored in casadi 3.8.2, so nothing relies on
them: each segment is its own integrator call (time is normalised, the segment length is a
parameter, so one integrator object serves every segment and every t_c), and an unstable
run is stopped between chunks once an angle has slipped (|delta - delta^s| > pi).

This module holds the Simulator and its entry points; the rest of simulation/ holds one
concern each: ``options`` (SimOptions, Outcome, RunStatus, T_CLEAR_MAX), ``scenario`` (the
fault's segments), ``classify`` (the outcome of a run), ``annotate`` (the energy along it),
``trajectory`` (the finished run and the post-fault loop), ``dae`` (the network DAE) and
``switching`` (current limiters).
"""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np

from ..tolerances import DAE_SEGMENT_TOL
from ..analysis.energy import EnergyFunction       # the type of run()'s energy argument
from ..analysis.equilibria import Equilibrium
from ..errors import NumericalError, ParameterError
from ..data.faults import Fault
from ..model.model import Model, lru_memo
from .annotate import energy_for
from .classify import has_slipped
from .dae import NetworkDAE, dae_segment
from .options import (EXPAND_MAX_N, LIMITED_MAX_STEPS, RunStatus, SimOptions, check_t_clear,
                      chunks, resolve_tolerances)
from .scenario import Scenario, scenario
from .switching import LimiterTrace, switched
from .trajectory import Trajectory, finish, post_fault_loop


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
            self._dae = lru_memo(model.memo, "network_dae", key, lambda: NetworkDAE(model), 8)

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
            if o.stop_on_slip and has_slipped(xx, sc.sep_post, self.model.N, o) and t0 < t_clear:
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
            return dae_segment(self._dae, self, sc, phase, x0, T, K)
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
                return finish(self, sc, np.concatenate(ts), np.vstack(xs), t_clear, i_clear,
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
        return finish(self, sc, t, X, t_clear, i_clear, status, msg, slipped, energy,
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
    E = energy_for(model, sc.sep_post, energy) if with_energy and \
        sc.post_sep == "stable" else None
    return sim.run(sc, t_clear, t_end, with_energy=with_energy, energy=E)
