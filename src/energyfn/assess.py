"""One-call transient stability assessment: V(t_c), V_cr, mu, verdict, and optionally the
simulated outcome beside it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .case import Case
from .cct import resolve_fault
from .critical import CriticalEnergy, critical_energy
from .energy import energy_function, stability_index
from .errors import NumericalError
from .faults import Fault
from .model import Model, build_model
from .simulate import Simulator, Trajectory, scenario


@dataclass(frozen=True)
class Assessment:
    V_tc: float
    V_cr: float | None
    mu: float | None
    predicted: str                    # "stable" | "unstable" | "uncertified"
    simulated: str | None             # an Outcome value, or None without --simulate
    t_clear: float
    fault: Fault
    criterion: str
    critical: CriticalEnergy
    trajectory: Trajectory | None = None

    def to_dict(self) -> dict:
        return {"V_tc": self.V_tc, "V_cr": self.V_cr, "mu": self.mu,
                "predicted": self.predicted, "simulated": self.simulated}


def assess(case_or_model: Case | Model, fault: Fault | str, t_clear: float,
           simulate: bool = False, *, criterion: str = "uep", t_end: float = 30.0,
           critical: CriticalEnergy | None = None, simulator: Simulator | None = None
           ) -> Assessment:
    """Energy verdict for ``fault`` cleared at ``t_clear`` (mu > 0: stable), optionally checked
    by a time-domain simulation."""
    model = case_or_model if isinstance(case_or_model, Model) else build_model(case_or_model)
    fault = resolve_fault(model, fault)
    sc = scenario(model, fault)
    E = energy_function(model, sc.sep_post)
    ce = critical or critical_energy(model, sc.sep_post, criterion, energy=E)
    sim = simulator or Simulator(model)
    traj = None
    if simulate:
        traj = sim.run(sc, t_clear, t_end, energy=E)
        x_tc = traj.x_clear
        outcome = traj.outcome.value
    else:
        x_tc = sc.sep_pre.x if t_clear == 0 else sim.integrate(
            sc.sep_pre.x, t_clear, sc.p_fault, sc.sep_pre.iref, sc.net_fault, 1)[1][-1]
        outcome = None
    V_tc = E.V(x_tc)
    if not np.isfinite(V_tc):
        raise NumericalError(f"V(t_c) is not finite ({V_tc})")
    if ce.value is None:
        mu, verdict = None, "uncertified"
    else:
        mu = stability_index(V_tc, ce.value)
        verdict = "stable" if mu > 0 else "unstable"
    return Assessment(V_tc=V_tc, V_cr=ce.value, mu=mu, predicted=verdict, simulated=outcome,
                      t_clear=t_clear, fault=fault, criterion=ce.criterion, critical=ce,
                      trajectory=traj)
