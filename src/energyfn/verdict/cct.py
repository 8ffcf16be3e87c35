"""Critical clearing time: by simulation (a bracketed search) and by energy
(V(x_fault(t)) = V_cr)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..tolerances import GRID_GUARD, REACHED_TIME
from ..analysis.critical import CriticalEnergy
from ..analysis.energy import EnergyFunction, energy_function
from ..errors import ParameterError
from ..data.faults import Fault
from ..model.model import Model
from ..simulation.options import STABLE_OUTCOMES, Outcome, SimOptions
from ..simulation.scenario import Scenario, resolve_fault, scenario
from ..simulation.simulate import Simulator, default_formulation
from .status import ExitReason
from ..simulation.switching import LimiterTrace


@dataclass(frozen=True)
class CCTResult:
    cct_simulation: float | None
    cct_energy: float | None        # first exit of the fault-on trajectory (energy alone)
    ratio: float | None             # cct_energy / cct_simulation (< 1: conservative)
    V_cr: float | None
    simulations: int
    message: str = ""
    criterion: str = ""
    V_cr_source: str | None = None  # pebs | cuep | uep | boundary
    exit_reason: ExitReason | None = None
    cct_confirmed: float | None = None   # largest t_c confirmed by a post-fault simulation
    #                                      into the certified ellipsoid, searched down from
    #                                      cct_energy (pebs-cuep: from the exit point's level)
    messages: tuple[str, ...] = ()
    energy_function: str | None = None   # paper | tef (None: no energy method run)
    above_t_max: bool = False       # no exit up to t_max and t_c = t_max confirmed: the
    #                                 confirmed CCT (t_max) is a lower bound

    @property
    def certified(self) -> bool:
        return self.V_cr is not None

    def to_dict(self) -> dict:
        return {"cct_simulation": self.cct_simulation, "cct_energy": self.cct_energy,
                "cct_confirmed": self.cct_confirmed, "ratio": self.ratio,
                "criterion": self.criterion, "energy_function": self.energy_function,
                "certified": self.certified, "V_cr": self.V_cr,
                "V_cr_source": self.V_cr_source, "exit_reason": self.exit_reason,
                "cct_above_t_max": self.above_t_max,
                "simulations": self.simulations, "messages": list(self.messages)}


VERIFY_BELOW = 3     # the VERIFY_BELOW * tol below the edge found are covered by stable
#                      runs at most tol apart (the search's own runs count)
SPLIT = 0.75         # the search probes at this fraction of its bracket: a stable run is
#                      followed until it settles, an unstable one stops at its slip
#                      (ACTIVSg2000 bus5260_trip: 86-110 s of simulated time and 22 s of
#                      wall against 0.6-0.9 s and 0.7-1.0 s), so probing high spends cheap
#                      runs to save expensive ones


def reference_run(sim: Simulator, sc: Scenario, t_clear: float, t_end: float = 30.0,
                  stable_outcomes=STABLE_OUTCOMES):
    """The run a clearing time is judged by (the simulated CCT's, the audit's and a screen
    by simulation): ``t_end`` s, followed while decaying (up to 4 x t_end); one neither
    settled nor slipped then (``sustained_oscillation``, lightly damped machines) is run
    again to the confirmation's horizon (twelve time constants of the slowest post-fault mode,
    at most 600 s) before it counts as unstable."""
    from .confirm import default_horizon

    tr = sim.run(sc, t_clear, t_end, with_energy=False)
    if tr.outcome is Outcome.sustained_oscillation and \
            Outcome.sustained_oscillation not in stable_outcomes:
        horizon = default_horizon(sc)
        if horizon > t_end:
            tr = sim.run(sc, t_clear, horizon, with_energy=False)
    return tr


def cct_simulation(sim: Simulator, sc: Scenario, *, tol: float = 1e-3, t_end: float = 30.0,
                   t_max: float = 2.0,
                   on_step: Callable[[float, bool], None] | None = None,
                   stable_outcomes=STABLE_OUTCOMES) -> tuple[float | None, int, str]:
    """Largest stable t_c to ``tol``: a bracket from ``t_max`` halving down (the unstable
    runs there stop at their slip, mostly during the fault), then a search probing at SPLIT
    of the bracket, with the VERIFY_BELOW * tol below the edge checked by stable runs at
    most ``tol`` apart (the search's own stable runs there count; an unstable one restarts
    the search below it: stability is not always monotone in t_c).

    A run is stable when its outcome is in ``stable_outcomes`` (default: returned_to_sep;
    for an undamped test system pass sustained_oscillation too). A run neither settled nor
    slipped at ``t_end`` (lightly damped machines: 1/sigma up to 100 s) is followed to the
    confirmation's horizon (twelve time constants of the slowest mode, at most 600 s) before it
    counts as unstable: a "sustained oscillation" at 30 s that settles later is no loss of
    synchronism (docs/method.md, Simulation). Returns (CCT, runs, message); the CCT is None
    when the run at ``t_max`` is stable.
    """
    count = 0
    seen: dict[float, bool] = {0.0: True}   # t_c = 0: no fault (the check below stops there)

    def stable(tc: float) -> bool:
        nonlocal count
        if tc in seen:
            return seen[tc]
        count += 1
        tr = reference_run(sim, sc, tc, t_end, stable_outcomes)
        ok = seen[tc] = tr.outcome in stable_outcomes
        if on_step:
            on_step(tc, ok)
        return ok

    if stable(t_max):
        return None, count, f"stable at t_c = {t_max:g} s, the largest tried (t_max): " \
                            "the CCT is above it"
    hi, lo = t_max, 0.5 * t_max
    while not stable(lo):
        hi, lo = lo, 0.5 * lo
        if lo < tol:
            lo = 0.0
            break
    floor = lo
    while True:
        while hi - lo > tol:
            mid = lo + SPLIT * (hi - lo)
            if stable(mid):
                lo = mid
            else:
                hi = mid
        # stability need not be monotone in t_c (multi-swing cases: docs/method.md,
        # Simulation): the points just below the edge found are simulated too, and an
        # unstable one moves the search below it
        bad = _verify_below(stable, seen, lo, max(floor, lo - VERIFY_BELOW * tol), tol)
        if bad is None:
            return lo, count, ""
        lo, hi = floor, bad


def _verify_below(stable, seen: dict, top: float, bottom: float, tol: float) -> float | None:
    """Stable runs from ``top`` down, each at most ``tol`` below the one before, until one is
    within ``tol`` of ``bottom`` (so no unstable band wider than tol lies unseen in between),
    reusing the runs already made (``seen``) and spacing new ones evenly across each gap to
    the next known run: the first unstable t_c met, or None. Each stable run saved counts
    (ACTIVSg2000: 22 s each)."""
    eps = tol * GRID_GUARD
    cur = top
    while cur > bottom + tol + eps:
        near = [t for t in seen if cur - tol - eps <= t < cur]
        if any(not seen[t] for t in near):
            return max(t for t in near if not seen[t])
        if near:
            cur = min(near)
            continue
        nxt = max(t for t in seen if t < cur)        # t_c = 0 is always known
        n_gap = int(np.ceil((cur - nxt) / tol - GRID_GUARD)) - 1       # runs to bridge to nxt
        n_end = int(np.ceil((cur - bottom - tol) / tol - GRID_GUARD))   # runs to end near bottom
        cur -= (cur - nxt) / (n_gap + 1) if n_gap <= n_end else tol
        if not stable(cur):
            return cur
    return None


def cct_energy(sim: Simulator, sc: Scenario, E: EnergyFunction, V_cr: float, *,
               t_max: float = 5.0) -> float | None:
    """First t at which V(x_fault(t)) reaches V_cr on the fault-on trajectory (V alone: the
    quantity the sensitivities differentiate; the verdict's first exit also watches Omega
    and the angles, docs/method.md C10). Dense output, cubic Hermite root with the exact
    dV/dt; None if V stays below V_cr up to ``t_max``."""
    return energy_exits(sim, sc, E, V_cr, t_max=t_max)[0]


def energy_exits(sim: Simulator, sc: Scenario, E: EnergyFunction, V_cr: float, *,
                 t_max: float = 5.0):
    """(:func:`cct_energy`, the verdict's first exit at the same V_cr: Omega as the paper
    has it and the angles too, C10) from one fault-on run, which reaches the V crossing."""
    from .analysis import fault_on, first_exit

    if V_cr is None or not (np.isfinite(V_cr) and V_cr > 0):
        raise ParameterError(f"the energy CCT needs a finite V_cr > 0, got {V_cr!r}: no "
                             f"certificate")
    fo = fault_on(sim, sc, E, t_max, stop_slip=np.inf, stop_V=V_cr)
    return first_exit(fo, V_cr, require_omega=False, slip=np.inf).t, first_exit(fo, V_cr)


def cct_confirmed(sim: Simulator, fa, *, tol: float = 1e-3,
                  counts: dict | None = None) -> float | None:
    """The largest t_c <= the widest exit (the energy CCT; for pebs-cuep where the CUEP's
    level was taken, the exit at the exit point's: ``fa.widest_exit``, C14) whose post-fault
    run reaches the certified ellipsoid, to ``tol``: down from there in doubling steps while
    the failures are slips, then a bracketed search probing at SPLIT of the bracket (same
    result, to ``tol``, as a bisection from 0 where the confirmations are monotone in
    t_c; ieee14_mixed ug_sag: 0.13 -> 0.055 s, benchmarks/bench_scale.py).
    Where the certified fault-on trajectory never exits (up to ``fa.exit.t_end``, t_max)
    the search starts there: confirmed at t_max, the CCT is above it, as the simulated CCT's
    search says when its run at t_max is stable. ``counts``, if given, receives how many
    confirmations entered the certified ellipsoid (``entered``: the expensive ones), and
    how many did not (``other``: a slip, mostly)."""
    from .analysis import confirm, local_certificate

    wide = fa.widest_exit           # pebs-cuep: up to the exit point's level (C14)
    t_hi = wide.t if fa.certified and wide is not None else None
    if t_hi is None:
        if not fa.certified or wide is None or wide.reason is not ExitReason.none:
            return None
        t_hi = wide.t_end + tol
    cert = local_certificate(sim.model, fa.scenario.sep_post)

    def verdict(tc):
        trace = LimiterTrace()      # the limiters' mode at x(t_c), for the confirmation
        x_tc = fa.fault_on.state_at(sim, fa.scenario, tc, trace)
        c = confirm(sim, fa.scenario, x_tc, cert, t_clear=tc, trace=trace).certified
        if counts is not None:
            k = "entered" if c else "other"
            counts[k] = counts.get(k, 0) + 1
        return c

    def ok(tc):
        return bool(verdict(tc))

    hi = max(t_hi - tol, 0.0)
    v = verdict(hi)
    if v:
        return hi
    # an energy CCT slightly above the true one is common: while the failures are slips
    # (cheap, the run slips within a second), step down in doubling steps; an undecided
    # confirmation (the whole horizon simulated) ends that, and the rest is a bisection
    step, lo = tol, None
    while lo is None and v is False:
        step *= 2
        cand = max(t_hi - tol - step, 0.0)
        v = verdict(cand)
        if v:
            lo = cand
        elif cand == 0.0:
            return None
        else:
            hi = cand
    if lo is None:
        lo = 0.0
        if not ok(lo):
            return None
    # probing high in the bracket, as cct_simulation does: a confirmation that slips is
    # cheap, one that enters the ellipsoid follows the run until it settles
    while hi - lo > tol:
        mid = lo + SPLIT * (hi - lo)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def _searched_up_to(fa) -> str:
    """Where cct_confirmed's search started, in words."""
    if fa.cct_energy is None:
        return (f"t_max = {fa.exit.t_end:g} s (no exit of the fault-on trajectory up to "
                f"there)")
    if fa.proof_exit is None or fa.proof_exit.t is None:
        return "the energy CCT"
    return f"{fa.proof_exit.t:.4g} s (the exit at the exit point's level, C14)"


def critical_clearing_time(model: Model, fault: Fault | str, method: str = "both", *,
                           tol: float = 1e-3, t_end: float = 30.0,
                           criterion: str | None = None, confirm: bool = True,
                           options: SimOptions | None = None, sim: Simulator | None = None,
                           ce: CriticalEnergy | None = None,
                           on_step: Callable[[float, bool], None] | None = None,
                           energy: str | None = None) -> CCTResult:
    """CCT by ``"simulation"``, ``"energy"`` or ``"both"`` (with their ratio).

    The energy CCT is the first exit of the fault-on trajectory (docs/method.md C10) with
    V_cr by ``criterion`` (default: ``pebs-cuep``, docs/method.md C14, C16); with ``confirm`` the
    largest t_c below it that a certified post-fault simulation confirms is reported too.
    ``energy``: the energy function (docs/method.md C18; None: the default). The simulated
    CCT uses ``sim`` when given, else the formulation of a plain simulation ("auto": the
    sparse network DAE at scale); the energy side always the reduced ODE.
    """
    from ..conventions import DEFAULT_CRITERION
    from .analysis import analyse_fault

    if method not in ("simulation", "energy", "both"):
        raise ParameterError(f"method must be simulation, energy or both, got {method!r}")
    if not (np.isfinite(tol) and tol > 0):
        raise ParameterError(f"tol must be a finite number > 0, got {tol!r}")
    criterion = criterion or DEFAULT_CRITERION
    fault = resolve_fault(model, fault)
    given = sim is not None
    sim = sim or Simulator(model, options=options)
    sc = scenario(model, fault)
    c_sim = c_en = c_conf = V_cr = source = reason = kind = None
    above = False
    n_sim, msgs = 0, []
    if method in ("energy", "both"):
        E = energy_function(model, sc.sep_post, kind=energy)
        kind = E.fns.kind
        fa = analyse_fault(sim, sc, E, criterion, critical=ce)
        V_cr, source, c_en = fa.V_cr, fa.source, fa.cct_energy
        reason = fa.exit.reason if fa.exit else None
        msgs += ([f"uncertified: {fa.reason}"] if fa.reason else []) + list(fa.messages)
        if model.switching:
            msgs.append("current limiters (docs/method.md C20-C22): the energy CCT (first exit) "
                        "uses V_cr of the unlimited post-fault grid and is no bound here; "
                        "the confirmed CCT is")
        if confirm and (c_en is not None or reason is ExitReason.none):
            c_conf = cct_confirmed(sim, fa, tol=tol)
            if c_conf is not None and c_en is not None and c_conf > c_en:
                msgs.append(f"the confirmed CCT {c_conf:g} s exceeds the energy CCT "
                            f"{c_en:g} s: the energy verdict takes the controlling UEP's "
                            f"lower level, the proof was tried up to the exit point's "
                            f"(docs/method.md C14)")
            if c_conf is None:
                msgs.append(f"no clearing time up to {_searched_up_to(fa)} is confirmed by "
                            f"a certified post-fault simulation")
            elif c_en is None and c_conf >= fa.exit.t_end - REACHED_TIME:
                above = True
                msgs.append(f"no exit of the fault-on trajectory up to "
                            f"{fa.exit.t_end:g} s (t_max), and t_c = {c_conf:g} s is "
                            f"confirmed: the CCT is above it")
            elif c_en is None:
                msgs.append(f"no exit of the fault-on trajectory up to {fa.exit.t_end:g} s "
                            f"(t_max), but the run cleared there is not confirmed: "
                            f"{c_conf:g} s is the largest confirmed t_c")
    if method in ("simulation", "both"):
        # the reference: the given simulator, else the formulation a plain simulation uses
        # (the sparse network DAE at scale: docs/method.md, Simulation)
        ref = sim if given or sim.formulation == default_formulation(model) else \
            Simulator(model, "auto", options=options)
        c_sim, n_sim, m = cct_simulation(ref, sc, tol=tol, t_end=t_end, on_step=on_step)
        if m:
            msgs.append(m)
    ratio = c_en / c_sim if (c_en is not None and c_sim) else None
    crit = criterion if method != "simulation" else None     # (no energy CCT was asked)
    return CCTResult(c_sim, c_en, ratio, V_cr, n_sim, "; ".join(msgs), crit, source,
                     reason, c_conf, tuple(msgs), kind, above)
