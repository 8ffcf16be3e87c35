"""Critical clearing time: by simulation (bisection) and by energy (V(x_fault(t)) = V_cr)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.optimize import brentq

from .critical import CriticalEnergy, critical_energy
from .energy import EnergyFunction, energy_function
from .errors import ParameterError
from .faults import Fault
from .model import Model
from .simulate import STABLE_OUTCOMES, Scenario, Simulator, SimOptions, scenario


@dataclass(frozen=True)
class CCTResult:
    cct_simulation: float | None
    cct_energy: float | None
    ratio: float | None             # cct_energy / cct_simulation (< 1: conservative)
    V_cr: float | None
    simulations: int
    message: str = ""

    def to_dict(self) -> dict:
        return {"cct_simulation": self.cct_simulation, "cct_energy": self.cct_energy,
                "ratio": self.ratio}


def resolve_fault(model: Model, fault: Fault | str) -> Fault:
    if isinstance(fault, str):
        faults = model.case.faults
        if fault not in faults:
            raise ParameterError(f"{model.case.file}: unknown fault {fault!r}; the case "
                                 f"defines {sorted(faults)}")
        return faults[fault]
    return fault


def cct_simulation(sim: Simulator, sc: Scenario, *, tol: float = 1e-3, t_end: float = 30.0,
                   t_start: float = 0.05, t_max: float = 2.0,
                   on_step: Callable[[float, bool], None] | None = None,
                   stable_outcomes=STABLE_OUTCOMES) -> tuple[float | None, int, str]:
    """Largest stable t_c to ``tol`` by bracketing then bisection (reuses the integrator).

    A run is stable when its outcome is in ``stable_outcomes`` (default: returned_to_sep;
    for an undamped test system pass sustained_oscillation too).
    """
    count = 0

    def stable(tc: float) -> bool:
        nonlocal count
        count += 1
        tr = sim.run(sc, tc, t_end, with_energy=False)
        ok = tr.outcome in stable_outcomes
        if on_step:
            on_step(tc, ok)
        return ok

    lo, hi = 0.0, t_start
    while stable(hi):
        lo, hi = hi, 2 * hi
        if hi > t_max:
            return None, count, f"stable for every t_c up to {lo:.3f} s"
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo, count, ""


def cct_energy(sim: Simulator, sc: Scenario, E: EnergyFunction, V_cr: float, *,
               t_max: float = 5.0, chunk: float = 0.05, points: int = 50) -> float | None:
    """First t at which V(x_fault(t)) reaches V_cr: one fault-on integration plus a root-find
    by re-integration from the last grid point before the crossing (no interpolation)."""
    iref = sc.sep_pre.iref
    x = sc.sep_pre.x.copy()
    t0 = 0.0
    if E.V(x) >= V_cr:
        return 0.0
    while t0 < t_max:
        ts, xs = sim.integrate(x, chunk, sc.p_fault, iref, sc.net_fault, points)
        Vs = [E.V(xx) for xx in xs]
        k = next((i for i, v in enumerate(Vs) if v >= V_cr), None)
        if k is not None:
            ta = 0.0 if k == 0 else ts[k - 1]
            xa = x if k == 0 else xs[k - 1]

            def g(tau):
                if tau - ta <= 0:
                    return E.V(xa) - V_cr
                return E.V(sim.integrate(xa, tau - ta, sc.p_fault, iref, sc.net_fault, 1)[1][-1]) - V_cr

            return t0 + brentq(g, ta, ts[k], xtol=1e-9)
        x = xs[-1]
        t0 += chunk
    return None


def critical_clearing_time(model: Model, fault: Fault | str, method: str = "both", *,
                           tol: float = 1e-3, t_end: float = 30.0, criterion: str = "uep",
                           options: SimOptions | None = None, sim: Simulator | None = None,
                           ce: CriticalEnergy | None = None,
                           on_step: Callable[[float, bool], None] | None = None) -> CCTResult:
    """CCT by ``"simulation"``, ``"energy"`` or ``"both"`` (with their ratio)."""
    if method not in ("simulation", "energy", "both"):
        raise ParameterError(f"method must be simulation, energy or both, got {method!r}")
    fault = resolve_fault(model, fault)
    sim = sim or Simulator(model, options=options)
    sc = scenario(model, fault)
    c_sim = c_en = V_cr = None
    n_sim, msgs = 0, []
    if method in ("energy", "both"):
        E = energy_function(model, sc.sep_post)
        ce = ce or critical_energy(model, sc.sep_post, criterion, energy=E)
        V_cr = ce.value
        if V_cr is None:
            msgs.append("no certified V_cr: " + "; ".join(ce.messages))
        else:
            c_en = cct_energy(sim, sc, E, V_cr)
            if c_en is None:
                msgs.append("V never reaches V_cr on the fault-on trajectory")
    if method in ("simulation", "both"):
        c_sim, n_sim, m = cct_simulation(sim, sc, tol=tol, t_end=t_end, on_step=on_step)
        if m:
            msgs.append(m)
    ratio = c_en / c_sim if (c_en is not None and c_sim) else None
    return CCTResult(c_sim, c_en, ratio, V_cr, n_sim, "; ".join(msgs))
