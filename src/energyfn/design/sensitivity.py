"""Exact parameter sensitivities of mu, V_cr, V(t_c) and the energy CCT.

The chain, all in CasADi:

* the SEP z_s = [delta^s, I_d, I_q] follows p by the implicit function theorem on the SEP
  residual r(z_s, p) = 0 (GFL current fixed point included);
* the selected UEP delta^u follows p by the IFT on f(delta^u, 0; p, I(p)) = 0;
* V_cr = V(delta^u, 0; delta^s, p, I) and V(t_c) = V(x(t_c); delta^s, p, I), where x(t_c)
  comes from the fault-on IDAS integration started at the SEP, differentiated by IDAS
  forward sensitivities (CasADi differentiates through the integrator);
* the energy CCT t* solves V(x(t*; p), p) = V_cr(p), so dt*/dp = (dV_cr/dp - dV/dp|t*) / V'(t*).

The same graph serves :mod:`energyfn.optimize` (simultaneous formulation).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..conventions import PAPER_CRITERION, PAPER_ONLY
from ..verdict.cct import resolve_fault
from ..analysis.critical import critical_energy
from ..analysis.energy import build_energy, energy_function, stability_index
from ..errors import ConvergenceError, ParameterError
from ..data.faults import Fault, LineOutage, SlackVoltageSag
from ..model.model import Model, lru_memo
from ..network.reduction import post_fault_fault, reduce
from ..simulation.scenario import scenario
from ..simulation.simulate import Simulator
from ..verdict.analysis import analyse_fault


class AssessmentGraph:
    """Symbolic V_cr, V(t_c) and dV/dt(t_c) as functions of (p, z_s, delta_post, delta_u, t_c).

    z_s = [delta^s, I_d, I_q] is the pre-fault SEP (the fault-on run starts there and fixes
    the GFL currents); delta_post the post-fault SEP's angles, the centre of V, and delta_u
    the selected UEP, both of the post-fault network. Without a trip the post-fault network
    is the pre-fault one and delta_post is delta^s (the delta_post input is then unused).
    Built once per (model, fault, network); the fault-on and post-fault networks are
    numeric, everything else symbolic.
    """

    def __init__(self, model: Model, fault: Fault, sim: Simulator | None = None):
        if isinstance(fault, LineOutage):
            raise ParameterError("sensitivities and optimisation support slack-voltage and bus "
                                 "faults (a line outage changes the post-fault SEP)")
        self.model, self.fault = model, fault
        m = model
        N = m.N
        self.sim = sim or Simulator(m)
        F = self.sim.reduced_integrator(1)
        self.net_pre = m.net0
        self.net_fault = reduce(m.case, fault).vector()
        post = post_fault_fault(fault)
        self.net_post = self.net_pre if post is None else reduce(m.case, post).vector()
        self.trip = post is not None
        fns = build_energy(m, "paper")       # sensitivities differentiate the paper's V (C16)
        self.fns = fns
        L = m.layout
        p = ca.MX.sym("p", L.n_p)
        zs = ca.MX.sym("zs", L.n_z)             # infinite bus: no w_s
        dpost = ca.MX.sym("dpost", N)
        du = ca.MX.sym("du", N)
        tc = ca.MX.sym("tc")
        ds, iref = zs[L.sep("delta")], zs[L.sep("iref")]
        dc = dpost if self.trip else ds                  # the centre of V
        net, netp = ca.DM(self.net_pre), ca.DM(self.net_post)
        pf = L.with_param(p, "slack.U", fault.U_fault) if isinstance(fault, SlackVoltageSag) \
            else p
        x0 = ca.vertcat(ds, ca.DM.zeros(N))
        xtc = F(x0=x0, p=L.pack(tc, pf, iref, ca.DM(self.net_fault)))["xf"][:, -1]
        V_tc = fns.V(xtc, dc, p, iref, netp)[0]
        V_cr = fns.V_delta(du, dc, p, iref, netp)
        dVdt = ca.dot(fns.grad_V(xtc, dc, p, iref, netp), m.f(xtc, pf, iref, ca.DM(self.net_fault)))
        r_sep = m.sep_residual(zs, p, net)[0]
        r_post = m.eq_residual(dpost, p, iref, netp)[0]
        r_uep = m.eq_residual(du, p, iref, netp)[0]
        ins = [p, zs, dpost, du, tc]
        names = ["p", "zs", "dpost", "du", "tc"]
        w = ca.vertcat(p, zs, dpost, du, tc)
        outs = ca.vertcat(V_cr, V_tc)
        self.values = ca.Function("values", ins, [V_cr, V_tc, dVdt, xtc], names,
                                  ["V_cr", "V_tc", "dVdt", "x_tc"])
        self.jac = ca.Function("jac_values", ins, [ca.jacobian(outs, w)], names, ["J"])
        self.res_jac = ca.Function("res_jac", ins,
                                   [ca.jacobian(r_sep, ca.vertcat(p, zs)),
                                    ca.jacobian(r_post, ca.vertcat(p, zs, dpost)),
                                    ca.jacobian(r_uep, ca.vertcat(p, zs, du))], names,
                                   ["dRsep", "dRpost", "dRuep"])
        # symbolic handles for the simultaneous optimisation
        self.sym = dict(p=p, zs=zs, dpost=dpost, du=du, tc=tc, V_cr=V_cr, V_tc=V_tc,
                        r_sep=r_sep, r_post=r_post, r_uep=r_uep, ds=ds, iref=iref)


GRAPH_CACHE_SIZE = 32


def assessment_graph(model: Model, fault: Fault) -> AssessmentGraph:
    """The graph of (model, fault), memoised on the fault and the network it is built from
    (``with_case`` copies share the memo: another network is another graph), LRU-bounded."""
    model.require_infinite_bus("the sensitivity graph", PAPER_ONLY)
    model.require_unlimited("the sensitivity graph")
    return lru_memo(model.memo, "assessment_graphs", (fault, model.net0.tobytes()),
                    lambda: AssessmentGraph(model, fault), GRAPH_CACHE_SIZE)


@dataclass(frozen=True)
class Sensitivity:
    params: tuple[str, ...]
    mu: float | None                # None when the trajectory exited before t_c
    V_cr: float
    V_tc: float
    cct_energy: float | None
    d_mu: dict
    d_V_cr: dict
    d_V_tc: dict
    d_cct_energy: dict
    criterion: str = PAPER_CRITERION
    exit_reason: str | None = None          # how the energy CCT (the verdict's first exit) ends
    message: str = ""

    def to_dict(self) -> dict:
        return {"criterion": self.criterion, "mu": self.mu, "V_cr": self.V_cr,
                "V_tc": self.V_tc, "cct_energy": self.cct_energy,
                "exit_reason": self.exit_reason, "d_mu": self.d_mu, "d_V_cr": self.d_V_cr,
                "d_V_tc": self.d_V_tc, "d_cct_energy": self.d_cct_energy,
                "message": self.message}


def expand_params(model: Model, params) -> list[str]:
    """``["gfm.D", "gfl1.KP"]`` -> ``["gfm1.D", "gfm2.D", "gfl1.KP"]`` (inverter-level names)."""
    out = []
    for key in params:
        for i in model.param_index(key):
            name = model.param_names[i]
            if name not in out:
                out.append(name)
    if not out:
        raise ParameterError("no parameters to differentiate")
    return out


def total_derivatives(G: AssessmentGraph, p, zs, dpost, du, tc) -> dict[str, np.ndarray]:
    """dV_cr/dp, dV(t_c)/dp (total, through the pre-fault SEP, the post-fault SEP and the
    UEP by the implicit function theorem), dV/dt at t_c, values."""
    m = G.model
    N, npar = m.N, m.p0.size
    nz = zs.size
    Rsep, Rpost, Ruep = (np.asarray(a) for a in G.res_jac(p, zs, dpost, du, tc))
    Rs_p, Rs_z = Rsep[:, :npar], Rsep[:, npar:]
    dz = -np.linalg.solve(Rs_z, Rs_p)                         # dz_s/dp
    Rq_p, Rq_z, Rq_d = Rpost[:, :npar], Rpost[:, npar:npar + nz], Rpost[:, npar + nz:]
    dq = -np.linalg.solve(Rq_d, Rq_p + Rq_z @ dz) if G.trip else np.zeros((N, npar))
    Ru_p, Ru_z, Ru_d = Ruep[:, :npar], Ruep[:, npar:npar + nz], Ruep[:, npar + nz:]
    dd = -np.linalg.solve(Ru_d, Ru_p + Ru_z @ dz)              # ddelta_u/dp
    J = np.asarray(G.jac(p, zs, dpost, du, tc))               # 2 x (npar + nz + 2N + 1)
    k = npar + nz
    Jp, Jz, Jq, Jd, Jt = J[:, :npar], J[:, npar:k], J[:, k:k + N], J[:, k + N:k + 2 * N], J[:, -1]
    tot = Jp + Jz @ dz + Jq @ dq + Jd @ dd
    vals = [np.asarray(v, dtype=float) for v in G.values(p, zs, dpost, du, tc)]
    return {"dV_cr": tot[0], "dV_tc": tot[1], "dVdt_tc": vals[2].item(), "V_cr": vals[0].item(),
            "V_tc": vals[1].item(), "dz": dz, "dq": dq, "dd": dd, "dV_tc_dt": float(Jt[1])}


def sensitivity(model: Model, fault: Fault | str, t_clear: float, params=("gfm.D",), *,
                criterion: str = PAPER_CRITERION, graph: AssessmentGraph | None = None
                ) -> Sensitivity:
    """Exact dmu/dp, dV_cr/dp, dV(t_c)/dp and d(energy CCT)/dp for each named parameter."""
    model.require_infinite_bus("sensitivity analysis", PAPER_ONLY)
    model.require_unlimited("sensitivity analysis")
    if criterion != "uep":
        raise ParameterError("sensitivities are implemented for criterion='uep' (the UEP "
                             "candidate); the dOmega candidate is not differentiated")
    fault = resolve_fault(model, fault)
    names = expand_params(model, params)
    idx = [model.param_names.index(k) for k in names]
    G = graph or assessment_graph(model, fault)
    sc = scenario(model, fault)
    sep = sc.sep_pre
    E = energy_function(model, sc.sep_post, G.fns)          # V of the post-fault system
    ce = critical_energy(model, sc.sep_post, "uep", energy=E, boundary=False)
    if ce.uep is None:
        raise ConvergenceError("no UEP satisfies the selection rule: V_cr has no UEP candidate "
                               "to differentiate")
    zs = np.concatenate([sep.delta, sep.iref])
    dpost = sc.sep_post.delta
    du = ce.uep.delta
    p = sep.p
    d = total_derivatives(G, p, zs, dpost, du, t_clear)
    V_cr, V_tc = d["V_cr"], d["V_tc"]
    mu = stability_index(V_tc, V_cr)
    dmu = (V_tc * d["dV_cr"] - V_cr * d["dV_tc"]) / V_cr**2
    # the energy CCT is the verdict's first exit (docs/method.md C10); where it is the V_cr
    # crossing, t* solves V(x(t*)) = V_cr and dt*/dp = (dV_cr/dp - dV/dp|t*) / V'(t*); an
    # exit from Omega or by a slip is the last sample before it (1 ms), not differentiated
    fa = analyse_fault(G.sim, sc, E, "uep", critical=ce)
    t_star, why = fa.cct_energy, fa.exit.reason if fa.exit else None
    dcct, msg = None, ""
    if why == "V_cr":
        ds = total_derivatives(G, p, zs, dpost, du, t_star)
        dcct = (ds["dV_cr"] - ds["dV_tc"]) / ds["dVdt_tc"]
    elif t_star is not None:
        msg = (f"the energy CCT ends by {fa.exit.message} (sampled at 1 ms): its derivative "
               f"is not defined by V and is not reported")
    pick = lambda v: {k: float(v[i]) for k, i in zip(names, idx)}  # noqa: E731
    d_mu = pick(dmu)
    if t_star is not None and t_star <= t_clear:
        # as assess: after the exit mu of V(t_c) is no margin (nor is its derivative)
        mu, d_mu = None, {k: None for k in names}
        msg = "; ".join(m for m in (msg, f"mu is not a margin here: the fault-on trajectory "
                                    f"left the estimate at {t_star:.4g} s, before t_c") if m)
    return Sensitivity(params=tuple(names), mu=mu, V_cr=V_cr, V_tc=V_tc, cct_energy=t_star,
                       d_mu=d_mu, d_V_cr=pick(d["dV_cr"]), d_V_tc=pick(d["dV_tc"]),
                       d_cct_energy=pick(dcct) if dcct is not None else
                       {k: None for k in names}, exit_reason=why, message=msg)
