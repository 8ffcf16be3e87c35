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
               t_max: float = 5.0, chunk: float = 0.1, points: int = 50) -> float | None:
    """First t at which V(x_fault(t)) reaches V_cr on the fault-on trajectory.

    One integration per ``chunk`` of dense output (2 ms spacing by default), V evaluated in
    one mapped call, and the crossing located on the cubic Hermite interpolant built from V
    and its exact derivative grad V . f_fault at the two bracketing samples.
    """
    iref = sc.sep_pre.iref
    x = sc.sep_pre.x.copy()
    if E.V(x) >= V_cr:
        return 0.0
    b = E._bound
    Vmap = E.mapped("V", points + 1)
    t0 = 0.0
    while t0 < t_max - 1e-12:
        ts, xs = sim.integrate(x, chunk, sc.p_fault, iref, sc.net_fault, points)
        X = np.vstack([x[None, :], xs]).T
        T = np.concatenate([[0.0], ts])
        V = np.asarray(Vmap(X, *b)[0]).ravel()
        k = int(np.argmax(V >= V_cr))
        if V[k] >= V_cr:
            dV = [float(np.dot(np.asarray(E.fns.grad_V(X[:, j], *b)).ravel(),
                               np.asarray(E.model.f(X[:, j], sc.p_fault, iref, sc.net_fault)).ravel()))
                  for j in (k - 1, k)]
            h = T[k] - T[k - 1]
            v0, v1, d0, d1 = V[k - 1], V[k], dV[0] * h, dV[1] * h

            def herm(s, v0=v0, v1=v1, d0=d0, d1=d1):
                return ((2 * s**3 - 3 * s**2 + 1) * v0 + (s**3 - 2 * s**2 + s) * d0
                        + (-2 * s**3 + 3 * s**2) * v1 + (s**3 - s**2) * d1 - V_cr)

            return t0 + T[k - 1] + h * brentq(herm, 0.0, 1.0, xtol=1e-12)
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
