"""Exact parameter sensitivities of mu, V_cr, V(t_c) and the energy CCT of the energy
verdict (docs/method.md C26).

The chain, all in CasADi:

* the SEP z_s = [delta^s, I_d, I_q(, w_s)] follows p by the implicit function theorem on
  the SEP residual r(z_s, p) = 0 (GFL current fixed point included); after a trip the
  post-fault SEP likewise on its own residual;
* V(t_c) = V(x(t_c)), x(t_c) from the fault-on IDAS integration started at the SEP,
  differentiated by IDAS forward sensitivities (CasADi differentiates through the
  integrator);
* V_cr by its source: a UEP (closest or controlling) by the IFT on f(x_u; p) = 0; the exit
  point's potential through the time t_e(p) at which the fault-on trajectory crosses the
  boundary the basin test locates, whose local condition comes from the reduced flow from
  it (CVODES sensitivities);
* the energy CCT t* solves V(x(t*; p), p) = V_cr(p), so dt*/dp = (dV_cr/dp - dV/dp|t*) / V'(t*).

The same graph (:class:`AssessmentGraph`) serves :mod:`energyfn.design.optimize`
(simultaneous formulation, the paper's V with the closest UEP).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from types import SimpleNamespace

import casadi as ca
import numpy as np

from ..conventions import DEFAULT_CRITERION, PAPER_CRITERION, PAPER_ONLY
from ..analysis.energy import build_energy, check_kind, energy_function, energy_reference, \
    stability_index
from ..errors import ConvergenceError, EnergyfnError, NumericalError, ParameterError, \
    in_words, one_of
from ..data.faults import Fault, LineOutage, SlackVoltageSag
from ..model.model import Model, lru_memo
from ..network.reduction import post_fault_fault, reduce
from ..simulation.scenario import resolve_fault, scenario
from ..simulation.simulate import Simulator
from ..verdict.analysis import analyse_fault
from ..verdict.exitpoint import BASIN_RADIUS, BASIN_SPAN, EXIT_TOL, FLOW_POINTS, angle_flow_end, \
    angle_flow_samples
from ..verdict.status import ExitReason
from .params import design_params


class AssessmentGraph:
    """Symbolic V_cr, V(t), dV/dt(t) and the exit point's basin function as functions of
    (p, z_s, ref_post, delta_u, t).

    z_s = [delta^s, I_d, I_q(, w_s)] is the pre-fault SEP (the fault-on run starts there and
    fixes the GFL currents); ref_post the post-fault SEP's angles (and frame frequency with
    no infinite bus, C23), the centre of V; delta_u an equilibrium of the post-fault
    network ([angles(, w)]: the closest or the controlling UEP). Without a trip the
    post-fault network is the pre-fault one and the centre is the pre-fault SEP (the
    ref_post input is then unused). Built once per (model, fault, energy function); the
    fault-on and post-fault networks are numeric, everything else symbolic. With current
    limiters the graph is of the unlimited (idle) equations: :func:`sensitivity` refuses
    a trajectory on which a limiter acts.
    """

    def __init__(self, model: Model, fault: Fault, sim: Simulator | None = None,
                 kind: str = "paper"):
        if isinstance(fault, LineOutage):
            raise ParameterError("sensitivities and optimisation need a fault with a fault-on "
                                 "period (a slack-voltage sag or a bus fault, cleared with or "
                                 "without a trip); a line outage has none")
        self.model, self.fault = model, fault
        m = model
        N, L = m.N, model.layout
        self.sim = sim or Simulator(m)
        idle = (False,) * m.n_modes if m.switching else None
        F = self.sim.reduced_integrator(1, idle)
        f = m.f_mode(idle) if idle is not None else m.f
        self.net_pre = m.net0
        self.net_fault = reduce(m.case, fault).vector()
        post = post_fault_fault(fault)
        self.net_post = self.net_pre if post is None else reduce(m.case, post).vector()
        self.trip = post is not None
        fns = build_energy(m, kind)
        self.fns, self.kind = fns, fns.kind
        p = ca.MX.sym("p", L.n_p)
        zs = ca.MX.sym("zs", L.n_z)
        dpost = ca.MX.sym("dpost", L.n_angle)
        du = ca.MX.sym("du", L.n_angle)
        tc = ca.MX.sym("tc")
        ds, iref, ws = zs[L.sep("delta")], zs[L.sep("iref")], zs[L.sep("w_s")]
        dc = dpost if self.trip else ca.vertcat(ds, ws)     # the centre of V (C23: with w_s)
        net, netp, netf = ca.DM(self.net_pre), ca.DM(self.net_post), ca.DM(self.net_fault)
        pf = L.with_param(p, "slack.U", fault.U_fault) if isinstance(fault, SlackVoltageSag) \
            else p
        # the pre-fault SEP's state: every device turning at w_s with no infinite bus
        x0 = ca.vertcat(ds, ca.repmat(ws, N, 1) if m.coi else ca.DM.zeros(N))

        def state(t):
            return F(x0=x0, p=L.pack(t, pf, iref, netf))["xf"][:, -1]

        xtc = state(tc)
        V_tc = fns.V(xtc, dc, p, iref, netp)[0]
        V_cr = fns.V_delta(du[:N], dc, p, iref, netp)
        dVdt = ca.dot(fns.grad_V(xtc, dc, p, iref, netp), f(xtc, pf, iref, netf))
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
        self._sym_at = (p, zs, dpost, tc, xtc, V_tc, dVdt, dc, iref, netp)
        # symbolic handles for the simultaneous optimisation
        self.sym = dict(p=p, zs=zs, dpost=dpost, du=du, tc=tc, V_cr=V_cr, V_tc=V_tc,
                        r_sep=r_sep, r_post=r_post, r_uep=r_uep, ds=ds, iref=iref)

    @cached_property
    def at_time(self) -> ca.Function:
        """(p, zs, dpost, t) -> V(x_f(t)), dV/dt along the fault-on flow, and the Jacobian of
        V(x_f(t)) in (p, zs, dpost, t): no UEP needed (pebs)."""
        p, zs, dpost, t, _, V, dVdt, *_ = self._sym_at
        return ca.Function("at_time", [p, zs, dpost, t],
                           [V, dVdt, ca.jacobian(V, ca.vertcat(p, zs, dpost, t))],
                           ["p", "zs", "dpost", "t"], ["V", "dVdt", "J"])

    @cached_property
    def uep_level(self) -> ca.Function:
        """(p, zs, dpost, du) -> V_cr = V(delta_u, 0), its Jacobian in (p, zs, dpost, du),
        and the UEP residual's in (p, zs, du): the UEP's part of the chain, no integrator."""
        S = self.sym
        p, zs, dpost, du = S["p"], S["zs"], S["dpost"], S["du"]
        return ca.Function("uep_level", [p, zs, dpost, du],
                           [S["V_cr"], ca.jacobian(S["V_cr"], ca.vertcat(p, zs, dpost, du)),
                            ca.jacobian(S["r_uep"], ca.vertcat(p, zs, du))],
                           ["p", "zs", "dpost", "du"], ["V_cr", "J", "dRuep"])

    @cached_property
    def _exit_expr(self):
        """The inputs (p, zs, dpost, te, s) and [V(delta_f(te), 0); phi_s(delta_f(te))]."""
        p, zs, dpost, te, xte, _, _, dc, iref, netp = self._sym_at
        N, L = self.model.N, self.model.layout
        s = ca.MX.sym("s")
        end = angle_flow_end(self.model)(x0=xte[:N], p=L.pack(s, p, iref, netp))["xf"][:, -1]
        return [p, zs, dpost, te, s], ca.vertcat(self.fns.V_delta(xte[:N], dc, p, iref, netp),
                                                 end)

    @cached_property
    def exit_point(self) -> ca.Function:
        """(p, zs, dpost, te, s) -> [V(delta_f(te), 0); phi_s(delta_f(te))] and its Jacobian
        in (p, zs, dpost, te): the potential at the fault-on angles at te and the reduced
        angle flow from them over the time s (C14). Built on first use (pebs)."""
        ins, outs = self._exit_expr
        return ca.Function("exit_point", ins, [outs, ca.jacobian(outs, ca.vertcat(*ins[:4]))],
                           ["p", "zs", "dpost", "te", "s"], ["values", "J"])

    @cached_property
    def exit_values(self) -> ca.Function:
        """:attr:`exit_point`'s values alone (no Jacobian)."""
        ins, outs = self._exit_expr
        return ca.Function("exit_values", ins, [outs], ["p", "zs", "dpost", "te", "s"],
                           ["values"])

    @cached_property
    def flow_jacobian(self) -> ca.Function:
        """(d, P) -> dphi/dd of the reduced angle flow over P[0] (packed parameters)."""
        m = self.model
        d = ca.MX.sym("d", m.N)
        P = ca.MX.sym("P", m.layout.n_packed(m.net0.size))
        end = angle_flow_end(m)(x0=d, p=P)["xf"][:, -1]
        return ca.Function("flow_jacobian", [d, P], [ca.jacobian(end, d)], ["d", "P"],
                           ["Phi"])


GRAPH_CACHE_SIZE = 32


def assessment_graph(model: Model, fault: Fault, kind: str = "paper") -> AssessmentGraph:
    """The graph of (model, fault, energy function ``kind``), memoised on the fault, the
    network it is built from (``with_case`` copies share the memo: another network is
    another graph) and the kind, LRU-bounded."""
    kind = check_kind(kind)
    if kind == "paper":
        model.require_infinite_bus("the sensitivity graph of the paper's V", PAPER_ONLY)
    return lru_memo(model.memo, "assessment_graphs", (fault, model.net0.tobytes(), kind),
                    lambda: AssessmentGraph(model, fault, kind=kind), GRAPH_CACHE_SIZE)


@dataclass(frozen=True)
class Sensitivity:
    params: tuple[str, ...]
    mu: float | None                # None when the trajectory exited before t_c
    V_cr: float
    V_tc: float
    cct_energy: float | None
    d_mu: dict                      # {parameter: derivative or None (not differentiable)}
    d_V_cr: dict
    d_V_tc: dict
    d_cct_energy: dict
    criterion: str = PAPER_CRITERION
    exit_reason: str | None = None          # how the energy CCT (the verdict's first exit) ends
    message: str = ""
    energy_function: str = "paper"
    source: str | None = None               # which candidate V_cr is (as assess's)
    # parameters whose derivative of V_cr (and so of mu and the energy CCT), or of the
    # energy CCT alone, is not defined, with the reason: a 1 % change switches V_cr's source
    # or UEP, leaves it uncertified or changes the exit's reason, or V_cr is the boundary
    # candidate (an NLP's optimum, not differentiated)
    not_differentiable: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"energy_function": self.energy_function, "criterion": self.criterion,
                "V_cr_source": self.source, "mu": self.mu, "V_cr": self.V_cr,
                "V_tc": self.V_tc, "cct_energy": self.cct_energy,
                "exit_reason": self.exit_reason, "d_mu": self.d_mu, "d_V_cr": self.d_V_cr,
                "d_V_tc": self.d_V_tc, "d_cct_energy": self.d_cct_energy,
                "not_differentiable": self.not_differentiable, "message": self.message}


def expand_params(model: Model, params) -> list[str]:
    """``["gfm.D", "gfl1.KP"]`` -> ``["gfm1.D", "gfm2.D", "gfl1.KP"]``: the model's names of
    the inverter parameters (:func:`design_params`; machines, ``sg.*``, are refused here:
    the paper-V optimiser varies inverters)."""
    dps = design_params(model, params)
    odd = [d.name for d in dps if d.scale != 1.0]
    if odd:
        raise ParameterError(f"the paper-V optimisation varies inverter parameters, not the "
                             f"machines' {', '.join(odd)} (use --energy tef)")
    return [d.name for d in dps]


def _implicit_seps(G: AssessmentGraph, Rsep, Rpost, npar: int, nz: int):
    """dz_s/dp and d(ref_post)/dp by the implicit function theorem on the SEP residuals
    (zero for the second without a trip: the centre is then the pre-fault SEP)."""
    Rs_p, Rs_z = Rsep[:, :npar], Rsep[:, npar:]
    dz = -np.linalg.solve(Rs_z, Rs_p)
    if not G.trip:
        return dz, np.zeros((G.model.layout.n_angle, npar))
    Rq_p, Rq_z, Rq_d = Rpost[:, :npar], Rpost[:, npar:npar + nz], Rpost[:, npar + nz:]
    return dz, -np.linalg.solve(Rq_d, Rq_p + Rq_z @ dz)


EXIT_REFINE = 1e-9      # the exit point's time, bisected further for its derivative (s)
DOMINANCE = 1e2         # sigma_1 / sigma_2 of the flow's Jacobian that makes c a condition
LINEAR = 1e-4          # rad: flows from either side of the exit point still this close


def _exit_point(b: SimpleNamespace, fa) -> tuple[np.ndarray | None, str | None]:
    """dV_exit/dp, V_exit = V(delta_f(t_e), 0) at the exit point (pebs, C14, C26), or None
    and why not. t_e(p) is where the fault-on trajectory crosses the boundary the basin
    test locates, c(delta_f(t_e; p); p) = 0 for a local condition c, so
    dt_e/dp = -(dc/dp) / (dc/dt_e), delta_f by IDAS and the reduced flow phi by CVODES
    sensitivities, through both SEPs by the implicit function theorem. The flows from
    either side of t_e tell which c:

    * they part (a fast flow passing a saddle): the boundary is the saddle's stable
      manifold; phi_s up to the last instant the two are within LINEAR stretches the one
      direction across it (sigma_1 > DOMINANCE sigma_2, left vector u): c = u'phi_s;
    * they stay together (a slow flow): the boundary is the basin test's own radius,
      c = +-(phi_span - delta^s)_i - BASIN_RADIUS for the angle i that reaches it."""
    G, model = b.G, b.G.model
    N, sc = model.N, fa.scenario
    if fa.cuep is None or fa.cuep.t_exit_point is None:
        return None, "there is no exit point"
    sep = sc.sep_post
    br = _exit_bracket(b, fa, sep)
    if br is None:
        return None, "the reduced flow does not bracket the exit point again"
    (ta, Da, da), (tb, Db) = br
    te = 0.5 * (ta + tb)
    apart = np.linalg.norm(Da - Db, axis=0)
    if apart[-1] < LINEAR:
        # the flow is slow: its end point is continuous across the exit point, which is
        # where it first ends BASIN_RADIUS from the SEP in one angle (C14's one-span test)
        g = _basin_offset(b, sep, tb)
        i = int(np.argmax(np.abs(g)))
        # c = s (phi - delta^s)_i - BASIN_RADIUS: delta^s (the post-fault SEP) moves too
        dsep = b.dq[:N] if b.G.trip else b.dz[model.layout.sep("delta")]
        return _crossing(b, te, BASIN_SPAN, np.eye(N)[i] * np.sign(g[i]), dsep)
    # the flows from either side part at the saddle: the boundary is its stable manifold,
    # and the flow map up to the last instant the two are within LINEAR stretches the one
    # direction across it
    j = int(np.flatnonzero(apart < LINEAR)[-1]) if apart[0] < LINEAR else 0
    s = (j + 1) / FLOW_POINTS * BASIN_SPAN
    Phi = np.asarray(G.flow_jacobian(da, model.layout.pack(s, sep.p, sep.iref, sep.net)))
    U, S, _ = np.linalg.svd(Phi)
    if S.size > 1 and not S[0] > DOMINANCE * S[1]:
        return None, (f"the reduced flow from the exit point stretches no single direction "
                      f"(singular values {S[0]:.3g}, {S[1]:.3g}): the boundary there has no "
                      f"smooth condition")
    return _crossing(b, te, s, U[:, 0])


def _angles_at(b: SimpleNamespace, t: float) -> np.ndarray:
    """The fault-on angles at t, as the graph integrates them."""
    x = b.G.values(b.p, b.zs, b.dpost, b.dpost, t)[3]
    return np.asarray(x, dtype=float).ravel()[:b.G.model.N]


def _basin_offset(b: SimpleNamespace, sep, t: float) -> np.ndarray:
    """phi(delta_f(t)) - delta^s over the basin test's span."""
    vals = np.asarray(b.G.exit_values(b.p, b.zs, b.dpost, t, BASIN_SPAN)).ravel()
    return vals[1:] - sep.delta


def _crossing(b: SimpleNamespace, te: float, s: float, u: np.ndarray, dref=None
              ) -> tuple[np.ndarray | None, str | None]:
    """dV_exit/dp where t_e(p) solves u'(phi_s(delta_f(t_e; p); p) - ref(p)) = const, ref
    moving by ``dref`` (N x n_p; None: fixed). In the stretching case the reference (the
    saddle) is not needed: its O(1) motion is negligible against u'dphi_s/dp, which grows
    with the stretching sigma_1."""
    vals, J = (np.asarray(v, dtype=float) for v in b.G.exit_point(b.p, b.zs, b.dpost, te, s))
    npar, nz, na = b.p.size, b.zs.size, b.dpost.size
    k = npar + nz
    tot = J[:, :npar] + J[:, npar:k] @ b.dz + J[:, k:k + na] @ b.dq   # rows: V_exit, phi_s
    c_t = float(u @ J[1:, -1])
    if not abs(c_t) > 1e-9 * np.linalg.norm(J[1:, -1]):
        return None, "the fault-on trajectory crosses the stability boundary tangentially"
    dphi = tot[1:] if dref is None else tot[1:] - dref
    dte = -(u @ dphi) / c_t
    return tot[0] + J[0, -1] * dte, None


def _exit_bracket(b: SimpleNamespace, fa, sep):
    """The exit point's bracket, bisected to EXIT_REFINE from the verdict's: ((t_in,
    flow from t_in, angles at t_in), (t_out, flow from t_out)), the flows sampled (FLOW_POINTS) over the
    basin test's span from the graph's own fault-on angles; None if not bracketed. Inside
    and outside by the sampled flow's end (tighter tolerances than the basin test's: near
    the boundary the two integrations may differ, and this one is differentiated)."""
    model = b.G.model

    def flow(t):
        d0 = _angles_at(b, t)
        D, _ = angle_flow_samples(model, sep, d0, BASIN_SPAN)
        if D is None:
            raise ConvergenceError("the reduced flow near the exit point failed")
        return t, D, bool(np.max(np.abs(D[:, -1] - sep.delta)) < BASIN_RADIUS), d0

    ta = fa.cuep.t_exit_point
    try:
        lo, hi = flow(max(ta - 2 * EXIT_TOL, 0.0)), flow(ta + 2 * EXIT_TOL)
        if not lo[2] or hi[2]:
            return None
        while hi[0] - lo[0] > EXIT_REFINE:
            mid = flow(0.5 * (lo[0] + hi[0]))
            lo, hi = (mid, hi) if mid[2] else (lo, mid)
    except ConvergenceError:
        return None
    return (lo[0], lo[1], lo[3]), (hi[0], hi[1])


def _uep_angles(model: Model, eq) -> np.ndarray:
    """An equilibrium's unknowns as the UEP residual takes them: [angles(, w)] (C19)."""
    return np.append(eq.delta, eq.x[model.N]) if model.coi else eq.delta


def _sep_unknowns(model: Model, sep) -> np.ndarray:
    """z_s = [delta^s, I_d, I_q(, w_s)] of the pre-fault SEP."""
    z = np.concatenate([sep.delta, sep.iref])
    return np.append(z, sep.x[model.N]) if model.coi else z


def _require_unlimited_along(model: Model, fa, t_end: float) -> None:
    """With current limiters: refuse where one acts on the fault-on trajectory up to
    ``t_end`` (the graph is of the idle equations; switches are not differentiated, C20)."""
    fo = fa.fault_on
    if not model.switching or fo.modes is None:
        return
    k = int(np.searchsorted(fo.t, t_end + 1e-9, side="right"))
    active = np.asarray(fo.modes[:k], dtype=bool)
    if active.any():
        j = int(np.argmax(active.any(axis=1)))
        names = [nm for nm, on in zip(model.switch_names(), active[j]) if on]
        raise ParameterError(f"a current limiter acts on the fault-on trajectory ({', '.join(names)} "
                             f"from t = {fo.t[j]:.4g} s): the limiter switches are not "
                             f"differentiated (docs/method.md C20, C21); the sensitivities "
                             f"hold only where no limiter acts up to t_c and the exit")


SENSITIVITY_CRITERIA = ("pebs-cuep", "pebs", "cuep", "uep")
SWITCH_STEP = 1e-2      # a relative change of p that switches pebs-cuep's candidate: kink


def sensitivity(model: Model, fault: Fault | str, t_clear: float, params=("gfm.D",), *,
                criterion: str = DEFAULT_CRITERION, energy: str | None = None,
                graph: AssessmentGraph | None = None, probe: bool = True) -> Sensitivity:
    """Exact dmu/dp, dV_cr/dp, dV(t_c)/dp and d(energy CCT)/dp for each named parameter, of
    the verdict :func:`energyfn.assess` gives with the same ``criterion`` and ``energy``
    (defaults: the same as assess; docs/method.md C26). V_cr is differentiated as its
    source is defined: a UEP (closest or controlling) by the implicit function theorem on
    f(x_u) = 0; the exit point (pebs) by the smooth condition the basin test locates,
    through IDAS sensitivities of the fault-on run and CVODES sensitivities of the reduced
    flow; the boundary candidate not at all. A parameter whose SWITCH_STEP change switches
    V_cr's source or UEP, or the exit's reason, is reported not differentiable, why said
    (``probe=False``: not looked for, two analyses per parameter saved; the optimiser's
    iterates)."""
    try:
        return _sensitivity(model, fault, t_clear, params, criterion, energy, graph, probe)
    except (RuntimeError, np.linalg.LinAlgError) as exc:     # an integrator, a singular IFT
        raise NumericalError(f"the sensitivities of {fault if isinstance(fault, str) else in_words(fault)} "
                             f"failed: {str(exc).splitlines()[-1] if str(exc) else exc!r}") from None


def _sensitivity(model, fault, t_clear, params, criterion, energy, graph, probe):
    """:func:`sensitivity` (its numerical failures become NumericalError there)."""
    if criterion not in SENSITIVITY_CRITERIA:
        raise ParameterError(f"sensitivities are defined for the criteria "
                             f"{one_of(SENSITIVITY_CRITERIA)}, not {criterion!r} (eq. (39)'s "
                             f"minimum over dOmega is an NLP's optimum, not differentiated)")
    kind = graph.kind if graph is not None else check_kind(energy)
    if kind == "paper":
        model.require_infinite_bus("sensitivities of the paper's V", PAPER_ONLY)
    fault = resolve_fault(model, fault)
    dps = design_params(model, params)
    names = [d.name for d in dps]
    G = graph or assessment_graph(model, fault, kind)
    sc = scenario(model, fault)
    fa = analyse_fault(G.sim, sc, energy_function(model, sc.sep_post, G.fns), criterion,
                       t_max=fault_on_horizon(t_clear))
    if not fa.certified:
        raise ConvergenceError(f"no certificate to differentiate for {in_words(fault)}: "
                               f"{fa.reason}")
    b = _base(G, fa, t_clear)
    dVcr, dxu, why = _d_critical(b, fa, fa.source)
    if dVcr is None:
        nd_v, nd_t = {k: why for k in names}, {}
    elif probe:
        nd_v, nd_t = _probe(model, G, fa, criterion, t_clear, dps, dxu)
    else:
        nd_v, nd_t = {}, {}
    ex, t_star = fa.exit, fa.cct_energy
    # V(t_c) where assess takes it: at t_c, or at the end of the stored fault-on run where
    # t_c lies past the first exit and that run (assess's t_capped)
    t_v = float(fa.fault_on.t[-1]) if ex is not None and ex.t is not None and \
        ex.t <= t_clear and t_clear > fa.fault_on.t[-1] else t_clear
    V_tc, _, dV_tc = _energy_at(b, t_v)
    dcct, msgs = _d_cct(b, ex, dVcr)
    mu = stability_index(V_tc, fa.V_cr)
    dmu = None if dVcr is None else (V_tc * dVcr - fa.V_cr * dV_tc) / fa.V_cr ** 2
    if t_star is not None and t_star <= t_clear:
        # as assess: after the exit mu of V(t_c) is no margin (nor is its derivative)
        mu, dmu = None, None
        msgs.append(f"mu is not a margin here: the fault-on trajectory left the estimate at "
                    f"{t_star:.4g} s, before t_c")

    for v, skip in ((dVcr, nd_v), (dcct, nd_t)):
        for d in dps:
            if v is not None and not np.isfinite(v[d.index]) and d.name not in nd_v:
                skip[d.name] = "the derivative is not finite here"

    def pick(v, skip):      # d/d(value) = d/dp[index] * scale (a machine's own rating)
        return {d.name: None if v is None or d.name in skip else float(v[d.index] * d.scale)
                for d in dps}

    return Sensitivity(params=tuple(names), mu=mu, V_cr=fa.V_cr, V_tc=V_tc,
                       cct_energy=t_star, d_mu=pick(dmu, nd_v), d_V_cr=pick(dVcr, nd_v),
                       d_V_tc=pick(dV_tc, {}), d_cct_energy=pick(dcct, {**nd_v, **nd_t}),
                       criterion=criterion, exit_reason=None if ex is None or
                       ex.reason is ExitReason.none else str(ex.reason),
                       message="; ".join(msgs), energy_function=G.kind, source=fa.source,
                       not_differentiable={**nd_t, **nd_v})


def fault_on_horizon(t_clear: float) -> float:
    """The fault-on horizon assess gives the verdict (:func:`energyfn.assess`)."""
    return max(2.0, 1.5 * t_clear)


def _base(G: AssessmentGraph, fa, t_clear: float) -> SimpleNamespace:
    """The numeric point the derivatives are taken at, and both SEPs' derivatives; refuses
    a limiter acting on the fault-on trajectory up to t_c and the exits."""
    model, sc = G.model, fa.scenario
    p, zs = sc.sep_pre.p, _sep_unknowns(model, sc.sep_pre)
    dpost = energy_reference(model, sc.sep_post)
    t_xp = fa.cuep.t_exit_point if fa.cuep is not None else None
    _require_unlimited_along(model, fa, max(t_clear, fa.cct_energy or 0.0, t_xp or 0.0))
    Rsep, Rpost, _ = (np.asarray(a) for a in G.res_jac(p, zs, dpost, dpost, t_clear))
    dz, dq = _implicit_seps(G, Rsep, Rpost, p.size, zs.size)
    return SimpleNamespace(G=G, p=p, zs=zs, dpost=dpost, dz=dz, dq=dq)


def _d_cct(b: SimpleNamespace, ex, dVcr) -> tuple[np.ndarray | None, list[str]]:
    """d(energy CCT)/dp where the first exit is the V crossing; else None, said."""
    if ex is not None and ex.reason is ExitReason.V_cr and dVcr is not None:
        _, vdot, dV_star = _energy_at(b, ex.t)
        return (dVcr - dV_star) / vdot, []
    if ex is not None and ex.reason in (ExitReason.omega, ExitReason.slip):
        return None, [f"the energy CCT ends by {ex.message} (sampled at 1 ms): its "
                      f"derivative is not defined by V and is not reported"]
    return None, []


def _probe(model: Model, G: AssessmentGraph, fa, criterion: str, t_clear: float, dps,
           dxu) -> tuple[dict[str, str], dict[str, str]]:
    """The verdict re-analysed at p +- SWITCH_STEP |p_k| for each parameter: where V_cr's
    source changes, or its UEP is another one (not the one the implicit function theorem
    continues), V_cr has a kink or a jump within that step; where the exit's reason
    changes, so has the energy CCT. Returns ({k: why} for V_cr, {k: why} for the CCT)."""
    p, fault = fa.scenario.sep_pre.p, fa.fault
    eq0 = _uep_of(fa)
    nd_v, nd_t = {}, {}
    for d in dps:
        k, v = d.name, d.value(p)
        h = SWITCH_STEP * max(abs(v), 1e-3)
        for sg in (1.0, -1.0):
            change = f"a {SWITCH_STEP:.0%} change of {k}"
            try:
                m2 = model.with_params({k: v + sg * h})
                sc2 = scenario(m2, fault)
                fa2 = analyse_fault(Simulator(m2), sc2,
                                    energy_function(m2, sc2.sep_post, G.fns), criterion,
                                    t_max=fault_on_horizon(t_clear))
            except EnergyfnError as exc:
                nd_v[k] = f"the verdict after {change} could not be computed ({exc})"
                break
            if not fa2.certified:
                nd_v[k] = f"{change} leaves V_cr uncertified ({fa2.reason})"
            elif fa2.source != fa.source:
                nd_v[k] = (f"{change} switches V_cr from the {fa.source} to the "
                           f"{fa2.source} candidate")
            elif eq0 is not None and not _continues(eq0, _uep_of(fa2),
                                                    sg * h * d.scale * dxu[:, d.index]):
                nd_v[k] = f"{change} makes V_cr another UEP's energy (the {fa.source} jumps)"
            r0 = fa.exit.reason if fa.exit else None
            r2 = fa2.exit.reason if fa2.exit else None
            if r2 != r0:
                nd_t[k] = f"{change} makes the first exit a {r2} exit (here: {r0})"
            if k in nd_v:
                break
    return nd_v, nd_t


def _uep_of(fa):
    """The equilibrium V_cr is the energy of (None for the exit point and the boundary)."""
    if fa.source == "cuep":
        return fa.cuep.eq
    if fa.source == "uep" and fa.critical is not None and fa.critical.uep is not None:
        return fa.critical.uep.eq
    return None


def _continues(eq0, eq1, step: np.ndarray) -> bool:
    """eq1 is eq0 moved by ``step`` (the IFT's first order), up to the second order. Not
    modulo 2 pi: V has linear terms, a 2 pi copy of a UEP has another energy."""
    if eq1 is None:
        return False
    N = eq0.delta.size
    gap = np.max(np.abs(eq1.delta - eq0.delta - step[:N]))
    return bool(gap <= max(1e-3, 0.1 * np.max(np.abs(step[:N]))))


def _energy_at(b: SimpleNamespace, t: float) -> tuple[float, float, np.ndarray]:
    """V(x_f(t)), dV/dt there, and the total dV(x_f(t))/dp (through both SEPs)."""
    V, vdot, J = (np.asarray(v, dtype=float) for v in b.G.at_time(b.p, b.zs, b.dpost, t))
    npar, nz = b.p.size, b.zs.size
    k = npar + nz
    J = J.ravel()
    tot = J[:npar] + J[npar:k] @ b.dz + J[k:k + b.dpost.size] @ b.dq
    return V.item(), vdot.item(), tot


def _uep_level(b: SimpleNamespace, du: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """dV_cr/dp and ddelta_u/dp for V_cr = V(delta_u, 0), delta_u by the implicit function
    theorem on the post-fault equilibrium residual, through both SEPs."""
    _, J, Ru = (np.asarray(a) for a in b.G.uep_level(b.p, b.zs, b.dpost, du))
    npar, nz, na = b.p.size, b.zs.size, b.dpost.size
    dd = -np.linalg.solve(Ru[:, npar + nz:], Ru[:, :npar] + Ru[:, npar:npar + nz] @ b.dz)
    J = J.ravel()
    k = npar + nz
    return J[:npar] + J[npar:k] @ b.dz + J[k:k + na] @ b.dq + J[k + na:] @ dd, dd


def _d_critical(b: SimpleNamespace, fa, source: str | None):
    """(dV_cr/dp, dx_u/dp or None, None) for V_cr's ``source``, or (None, None, why) where
    it is not differentiable."""
    if source in ("uep", "cuep"):
        return (*_uep_level(b, _uep_angles(b.G.model, _uep_of(fa))), None)
    if source == "pebs":
        d, why = _exit_point(b, fa)
        return d, None, why
    return None, None, ("V_cr is the boundary candidate (the minimum of V over the edge of "
                        "Omega, an NLP's optimum), which is not differentiated")
