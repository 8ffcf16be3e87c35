"""Optimisation of GFM damping and PLL gains for transient-stability margin (IPOPT).

Formulation: **simultaneous**. The decision vector holds the varied parameters q, the SEP
unknowns z_s = [delta^s, I_d, I_q] and the selected UEP delta^u (plus the energy CCT t* for
``max-cct``); the SEP and UEP enter as equality constraints r_sep(z_s, p) = 0 and
f(delta^u, 0; p, I) = 0, and V(t_c) comes from the fault-on IDAS integration embedded in the
NLP graph. Why simultaneous rather than nested: CasADi supplies exact first derivatives of
every piece (including IDAS forward sensitivities), so IPOPT sees one smooth NLP with no inner
Newton loops whose tolerances would pollute the gradients; the SEP and UEP are kept on their
branch by boxes of +-0.5 rad around their starting values (an equilibrium constraint alone
could jump to another root). The Hessian is exact by default (CasADi's second-order
sensitivities through IDAS): measured on the 14-bus case, L-BFGS stalled at 100 iterations
with (D1, D2) = (7.4, 14.9) on max-cct while the exact Hessian reached the optimum (20, 20)
in 10 iterations; ``hessian="limited-memory"`` remains available. Objectives are scaled so
that 1 % of the starting value is one unit.

After the solve every result is re-evaluated the slow, independent way: a fresh build of the
case with the optimal parameters, the SEP and UEP re-solved with the default selection rule,
mu and the energy CCT recomputed, and the simulated CCT (cct_simulation) and the outcome at
t_c compared before/after.
"""

from __future__ import annotations

from types import SimpleNamespace

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..verdict.assess import assess
from ..verdict.cct import critical_clearing_time, energy_exits, resolve_fault
from ..verdict.status import ExitReason
from ..analysis.critical import critical_energy
from ..analysis.energy import build_energy, check_kind, energy_function
from ..analysis.equilibria import find_sep
from ..conventions import PAPER_ONLY
from ..errors import ConvergenceError, ParameterError, in_words, one_of
from ..model.model import Model, build_model
from ..network.reduction import post_fault_fault
from .sensitivity import AssessmentGraph, assessment_graph, expand_params
from .worstcase import WORST_OBJECTIVES, optimize_worst, verify_worst
from ..simulation.scenario import scenario
from ..simulation.simulate import Simulator

OBJECTIVES = ("max-mu", "max-cct", "min-damping", "max-margin")


@dataclass(frozen=True)
class OptimizeResult:
    status: str                 # IPOPT return status
    success: bool
    objective: float            # in the objective's natural sign (mu, CCT, cost, margin)
    params: dict                # inverter-level name -> optimal value
    before: dict
    after: dict
    history: list = field(default_factory=list)   # objective per IPOPT iteration
    iterations: int = 0
    kkt: dict = field(default_factory=dict)
    message: str = ""
    energy_function: str = "paper"  # the energy function and criterion optimised
    criterion: str = "uep"
    solver: str = "ipopt"           # ipopt (simultaneous, paper V) | slp (nested max-min)
    # the nested max-min's check: per contingency the energy and simulated CCTs before and
    # after, the confirmed CCT of the worst (:func:`worstcase.verify_worst`); {} otherwise
    verification: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"status": self.status, "objective": self.objective, "params": self.params,
                "before": self.before, "after": self.after, "iterations": self.iterations,
                "history": self.history, "kkt": self.kkt, "message": self.message,
                "energy_function": self.energy_function, "criterion": self.criterion,
                "solver": self.solver, "verification": self.verification}


def _parse_bounds(model: Model, names: list[str], bounds: dict | None) -> tuple[np.ndarray, np.ndarray]:
    lb = np.full(len(names), -np.inf)
    ub = np.full(len(names), np.inf)
    for key, (lo, hi) in (bounds or {}).items():
        hit = False
        for i in model.param_index(key):
            nm = model.param_names[i]
            if nm in names:
                k = names.index(nm)
                lb[k], ub[k] = lo, hi
                hit = True
        if not hit:
            raise ParameterError(f"--bounds {key}: not a varied parameter (--vary "
                                 f"{','.join(names)}); a bound on it would be ignored")
    # no explicit bounds: one decade around the nominal for gains, +-50 % for set-points
    p0 = dict(zip(model.param_names, model.p0))
    for k, nm in enumerate(names):
        v = abs(p0[nm])
        attr = nm.split(".")[1]
        if attr in ("D", "J", "KP", "KI"):
            lo, hi = (v / 10, v * 10) if v > 0 else (0.0, 1.0)
        else:
            lo, hi = p0[nm] - 0.5 * v, p0[nm] + 0.5 * v
        if not np.isfinite(lb[k]):
            lb[k] = lo
        if not np.isfinite(ub[k]):
            ub[k] = hi
    return lb, ub


def parse_bounds_text(items) -> dict:
    """``["gfm.D=0.1:20", ...]`` -> ``{"gfm.D": (0.1, 20.0)}``."""
    out = {}
    for it in items or []:
        if "=" not in it or ":" not in it.split("=", 1)[1]:
            raise ParameterError(f"--bounds expects key=lo:hi, got {it!r}")
        k, v = it.split("=", 1)
        lo, hi = v.split(":", 1)
        try:
            lo_f, hi_f = float(lo), float(hi)
        except ValueError:
            raise ParameterError(f"--bounds {k}: not numbers in {v!r}") from None
        if not lo_f < hi_f:
            raise ParameterError(f"--bounds {k}: need lo < hi, got {v!r}")
        out[k.strip()] = (lo_f, hi_f)
    return out


def evaluate(model: Model, faults, t_clear: float | None, *, with_simulation: bool = True,
             sim_tol: float = 1e-3) -> dict:
    """The independent re-evaluation used for before/after: mu, V_cr, CCTs, margin.

    It uses the criterion the optimisation differentiates, ``uep`` (the closest UEP: a
    smooth function of the parameters; the controlling UEP may jump between UEPs), energy
    verdicts alone (no confirmation), and says so in ``criterion``; the paper's V, as
    differentiated."""
    sep = find_sep(model)
    E = energy_function(model, sep, kind="paper")
    ce = critical_energy(model, sep, energy=E, boundary=False)
    out = {"criterion": "uep", "V_cr": ce.value, "lambda_min_sep": E.lambda_min(sep.delta) if model.n else None,
           "uep": ce.uep.delta.tolist() if ce.uep else None, "faults": {}}
    sim = Simulator(model)
    for f in faults:
        fault = resolve_fault(model, f)
        name = f if isinstance(f, str) else fault.name
        d = {}
        # the pre-fault candidates serve every fault without a trip; a trip has its own
        ce_f = ce if post_fault_fault(fault) is None else None
        if t_clear is not None:
            a = assess(model, fault, t_clear, simulate=with_simulation, critical=ce_f,
                       simulator=sim, criterion="uep", confirm_mode="never", energy="paper")
            d.update(mu=a.mu, V_tc=a.V_tc, simulated=a.simulated)
        r = critical_clearing_time(model, fault, "both" if with_simulation else "energy",
                                   ce=ce_f, sim=sim, tol=sim_tol, criterion="uep", confirm=False,
                                   energy="paper")
        d.update(cct_energy=r.cct_energy, cct_simulation=r.cct_simulation, V_cr=r.V_cr)
        out["faults"][name] = d
    first = out["faults"][next(iter(out["faults"]))] if out["faults"] else {}
    # the top-level V_cr is the first fault's (the post-fault one for a trip), beside its mu
    out.update(mu=first.get("mu"), cct_energy=first.get("cct_energy"),
               cct_simulation=first.get("cct_simulation"), V_cr=first.get("V_cr", out["V_cr"]))
    return out


class _NLP:
    """The decision variables and constraints of the problem, in the order they are added."""

    def __init__(self):
        self.w, self.w0, self.lbw, self.ubw = [], [], [], []
        self.g, self.lbg, self.ubg = [], [], []
        self.at: dict[str, slice] = {}      # each variable's place in the solution

    def var(self, sym, x0, lo, hi):
        k = sum(w.numel() for w in self.w)
        self.at[sym.name()] = slice(k, k + sym.numel())
        self.w.append(sym)
        self.w0.append(x0)
        self.lbw.append(lo)
        self.ubw.append(hi)
        return sym

    def con(self, expr, lo, hi):
        self.g.append(expr)
        self.lbg.append(lo)
        self.ubg.append(hi)

    @staticmethod
    def flat(vs) -> np.ndarray:
        return np.concatenate([np.atleast_1d(np.asarray(v, float)).ravel() for v in vs])


def _parse_constraints(objective, constraints, t_clear, mu_min, n) -> tuple[list, bool]:
    """(mu lower bounds, whether the PLL bound (49) is wanted), validated."""
    cons_mu, want_pll = [], False
    for c in constraints or ():
        c = c.strip()
        if c == "pll-bound":
            want_pll = True
        elif c.startswith("mu>="):
            try:
                cons_mu.append(float(c[4:]))
            except ValueError:
                raise ParameterError(f"--constraint {c!r}: 'mu>=' needs a number, got "
                                     f"{c[4:]!r}") from None
        elif c:
            raise ParameterError(f"unknown constraint {c!r}; use 'pll-bound' or 'mu>=X'")
    if cons_mu and t_clear is None:
        raise ParameterError("mu constraints need t_clear (--tc)")
    if objective == "min-damping":
        cons_mu.append(mu_min)
    if (want_pll or objective == "max-margin") and n == 0:
        raise ParameterError("Omega constraints need at least one GFL inverter")
    return cons_mu, want_pll


def _omega_psd(ctx):
    """Symbols for M(delta^s) - s I = L L' with L lower triangular (diag(L) >= 0: ``lo``)."""
    n = ctx.m.n
    nL = n * (n + 1) // 2
    Lv = ca.MX.sym("L", nL)
    Lm = ca.MX.zeros(n, n)
    k = 0
    for i in range(n):
        for j in range(i + 1):
            Lm[i, j] = Lv[k]
            k += 1
    Mmat = ctx.fns.M_delta(ctx.ds, ctx.ds, ctx.p, ctx.iref, ctx.net)
    lo = np.full(nL, -np.inf)
    lo[[i * (i + 1) // 2 + i for i in range(n)]] = 0.0
    return Lv, Lm, Mmat, nL, lo


def _base_problem(m: Model, names, idx, q0, lb_q, ub_q, faults):
    """The starting SEP and UEP, the parameter, SEP and UEP variables with their residual
    equalities, and V_cr (the UEP's potential energy): a context and the NLP so far."""
    N = m.N
    p_start = m.p0.copy()
    p_start[idx] = q0
    sep = find_sep(m, p=p_start)
    fns = build_energy(m, "paper")       # sensitivities differentiate the paper's V (C16)
    E = energy_function(m, sep, fns)
    ce = critical_energy(m, sep, energy=E, boundary=False)
    if ce.uep is None:
        raise ConvergenceError("no UEP satisfies the selection rule at the starting point")
    _require_certificate(ce, "the pre-fault grid")
    L = m.layout                         # infinite bus: zs = [delta, iref], no w_s
    zs0 = np.concatenate([sep.delta, sep.iref])
    zd, zi = L.sep("delta"), L.sep("iref")
    du0 = ce.uep.delta
    fault_objs = [resolve_fault(m, f) for f in faults]
    nlp = _NLP()
    q = nlp.var(ca.MX.sym("q", len(names)), q0, lb_q, ub_q)
    zs = nlp.var(ca.MX.sym("zs", zs0.size), zs0,
                 np.concatenate([zs0[zd] - 0.5, zs0[zi] - 0.5 * np.abs(zs0[zi]) - 0.05]),
                 np.concatenate([zs0[zd] + 0.5, zs0[zi] + 0.5 * np.abs(zs0[zi]) + 0.05]))
    du = nlp.var(ca.MX.sym("du", N), du0, du0 - 0.5, du0 + 0.5)
    S = np.zeros((m.p0.size, len(names)))
    S[idx, range(len(names))] = 1.0
    base = m.p0.copy()
    base[idx] = 0.0
    p = ca.DM(base) + ca.mtimes(ca.DM(S), q)
    net = ca.DM(m.net0)
    r_sep = m.sep_residual(zs, p, net)[0]
    r_uep = m.eq_residual(du, p, zs[zi], net)[0]
    for r in (r_sep, r_uep):
        nlp.con(r, np.zeros(r.shape[0]), np.zeros(r.shape[0]))
    ds, iref = zs[zd], zs[zi]
    ctx = SimpleNamespace(nlp_at=nlp.at, m=m, names=names, q=q, q0=q0, zs=zs, zs0=zs0, du=du, du0=du0, p=p,
                          p_start=p_start, net=net, ds=ds, iref=iref, sep=sep, fns=fns, E=E,
                          ce=ce, fault_objs=fault_objs,
                          graphs=[assessment_graph(m, f) for f in fault_objs],
                          V_cr=fns.V_delta(du, ds, p, iref, net))
    ctx.post = [_post_fault(ctx, nlp, Gr) for Gr in ctx.graphs]
    ctx.notes = []
    return ctx, nlp


def _post_fault(ctx, nlp: _NLP, Gr: AssessmentGraph) -> SimpleNamespace:
    """The post-fault SEP, UEP and V_cr of one fault. Without a trip they are the pre-fault
    ones (shared by every such fault); a fault-and-trip gets its own post-fault SEP and UEP
    variables with their residual equalities on the post-fault network."""
    shared = SimpleNamespace(dpost=ctx.ds, dpost0=ctx.sep.delta, du=ctx.du, du0=ctx.du0,
                             V_cr=ctx.V_cr, E=ctx.E, ce=ctx.ce,
                             sc=scenario(ctx.m, Gr.fault, ctx.sep))
    if not Gr.trip:
        return shared
    m, N, sc = ctx.m, ctx.m.N, shared.sc
    E = energy_function(m, sc.sep_post, ctx.fns)
    ce = critical_energy(m, sc.sep_post, energy=E, boundary=False)
    if ce.uep is None:
        raise ConvergenceError(f"no UEP of the post-fault network of {in_words(Gr.fault)} satisfies the "
                               "selection rule at the starting point")
    _require_certificate(ce, f"the post-fault grid of {in_words(Gr.fault)}")
    d0, u0 = sc.sep_post.delta, ce.uep.delta
    dpost = nlp.var(ca.MX.sym("dpost", N), d0, d0 - 0.5, d0 + 0.5)
    du = nlp.var(ca.MX.sym("du_post", N), u0, u0 - 0.5, u0 + 0.5)
    netp = ca.DM(Gr.net_post)
    for r in (m.eq_residual(dpost, ctx.p, ctx.iref, netp)[0],
              m.eq_residual(du, ctx.p, ctx.iref, netp)[0]):
        nlp.con(r, np.zeros(r.shape[0]), np.zeros(r.shape[0]))
    return SimpleNamespace(dpost=dpost, dpost0=d0, du=du, du0=u0, E=E, ce=ce, sc=sc,
                           V_cr=ctx.fns.V_delta(du, dpost, ctx.p, ctx.iref, netp))


def _require_certificate(ce, where: str) -> None:
    """The optimisation differentiates the paper's V at the closest UEP (C16): refuse, with
    the reason, where that V_cr certifies nothing (V_cr <= 0, e.g. a lossy grid with
    machines, on which the paper's V has no minimum at the SEP)."""
    v = ce.V_uep
    if ce.value is None or not ce.value > 0:
        shown = "none" if v is None else f"{v:.4g}"
        raise ConvergenceError(
            f"parameter optimisation differentiates the paper's V at the closest UEP "
            f"(docs/method.md C16), and on {where} that V_cr = {shown} certifies nothing "
            f"(it must be > 0) at the starting point: no energy CCT or margin to optimise "
            f"(assess and cct use the transient energy function there)")


def _require_v_crossing(fault, ex, t_v: float) -> None:
    """max-cct maximises the time t_v at which V reaches V_cr (C16); refuse where the
    energy CCT reported before and after, the first exit ``ex``, is another exit (the
    damping region Omega, or an angle turning by pi, located on 1 ms samples): moving the V
    crossing would not move it, and the run would walk the parameters to their bounds for
    nothing."""
    if ex.reason is not ExitReason.V_cr:
        raise ConvergenceError(
            f"the energy CCT of {in_words(fault)} is where {ex.message} ({ex.t:.4g} s, "
            f"before V reaches V_cr at {t_v:.4g} s): max-cct moves the V crossing, which "
            f"does not set this CCT, so the objective is flat in the varied parameters "
            f"(try another fault, or max-mu at a t_c)")


def _mu_of(ctx, k: int, tc):
    """mu of fault k at t_c, symbolic (its own post-fault V and V_cr)."""
    po = ctx.post[k]
    V_tc = ctx.graphs[k].values(ctx.p, ctx.zs, po.dpost, po.du, tc)[1]
    return (po.V_cr - V_tc) / po.V_cr


def _add_pll_bound(ctx, nlp: _NLP, margin_eps: float) -> None:
    """M(delta^s) >= margin_eps I (for a common K_P/K_I ratio the bound (49))."""
    n = ctx.m.n
    Mk = np.asarray(ctx.E.M(ctx.sep.delta)) - margin_eps * np.eye(n)
    try:
        L0 = np.linalg.cholesky(Mk)
    except np.linalg.LinAlgError:
        # only IPOPT's starting value of the factor: the equality M - eps I = L L' is
        # enforced at the solution whatever the start; said in the result's message
        L0 = np.eye(n) * 1e-3
        ctx.notes.append("the starting point violates the PLL bound (M(delta^s) - eps I is "
                         "not positive definite there): IPOPT starts infeasible")
    Lv, Lm, Mmat, nL, lo = _omega_psd(ctx)
    nlp.var(Lv, L0[np.tril_indices(n)], lo, np.full(nL, np.inf))
    nlp.con(_tril(Mmat - margin_eps * ca.DM.eye(n) - ca.mtimes(Lm, Lm.T)), np.zeros(nL),
            np.zeros(nL))


def _objective(ctx, nlp: _NLP, objective, t_clear, weights) -> tuple:
    """(f, scale, sign): the scaled objective (1 % of its start value = one unit)."""
    m, graphs = ctx.m, ctx.graphs
    if objective == "max-mu":
        mus0 = [float((po.ce.value - po.E.V(_x_tc(Gr, ctx.p_start, ctx.zs0, po, t_clear)))
                      / po.ce.value) for Gr, po in zip(graphs, ctx.post)]
        tau = nlp.var(ca.MX.sym("tau"), [min(mus0)], [-np.inf], [1.0])
        for k in range(len(graphs)):
            nlp.con(_mu_of(ctx, k, t_clear) - tau, [0.0], [np.inf])
        scale = 0.01 * max(abs(min(mus0)), 1e-3)
        return -tau / scale, scale, -1.0
    if objective == "max-cct":
        t_stars = []
        for Gr, fo, po in zip(graphs, ctx.fault_objs, ctx.post):
            ts0, ex = energy_exits(Gr.sim, po.sc, po.E, po.ce.value)
            if ts0 is None:
                raise ConvergenceError(f"V never reaches V_cr on the fault-on trajectory of "
                                       f"{in_words(fo)}: no energy CCT to maximise")
            _require_v_crossing(fo, ex, ts0)
            t_stars.append(ts0)
        tsv = nlp.var(ca.MX.sym("tstar", len(graphs)), t_stars, np.zeros(len(graphs)),
                      np.full(len(graphs), 5.0))
        tau = nlp.var(ca.MX.sym("tau"), [min(t_stars)], [0.0], [5.0])
        for k, (Gr, po) in enumerate(zip(graphs, ctx.post)):
            nlp.con(Gr.values(ctx.p, ctx.zs, po.dpost, po.du, tsv[k])[1] - po.V_cr, [0.0],
                    [0.0])
            nlp.con(tsv[k] - tau, [0.0], [np.inf])
        scale = 0.01 * min(t_stars)
        return -tau / scale, scale, -1.0
    if objective == "min-damping":
        wts = np.array([(weights or {}).get(nm, 1.0) for nm in ctx.names])
        scale = 0.01 * max(float(np.dot(wts, ctx.q0)), 1e-3)
        return ca.dot(ca.DM(wts), ctx.q) / scale, scale, 1.0
    # max-margin
    n = m.n
    lam0 = ctx.E.lambda_min(ctx.sep.delta)
    L0 = np.linalg.cholesky(np.asarray(ctx.E.M(ctx.sep.delta)) - (lam0 - 1e-3) * np.eye(n))
    Lv, Lm, Mmat, nL, lo = _omega_psd(ctx)
    nlp.var(Lv, L0[np.tril_indices(n)], lo, np.full(nL, np.inf))
    s_var = nlp.var(ca.MX.sym("s"), [lam0 - 1e-3], [-np.inf], [np.inf])
    nlp.con(_tril(Mmat - s_var * ca.DM.eye(n) - ca.mtimes(Lm, Lm.T)), np.zeros(nL),
            np.zeros(nL))
    scale = 0.01 * max(abs(lam0), 1e-3)
    return -s_var / scale, scale, -1.0


def _solve(nlp: _NLP, f_obj, *, hessian, max_iter, tol):
    """IPOPT on the assembled problem: (solution, stats, stacked constraints)."""
    G_all = ca.vertcat(*nlp.g)
    solver = ca.nlpsol("opt", "ipopt", {"x": ca.vertcat(*nlp.w), "f": f_obj, "g": G_all}, {
        "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
        "ipopt.hessian_approximation": hessian, "ipopt.max_iter": max_iter,
        "ipopt.tol": tol, "ipopt.acceptable_tol": 1e-6})
    lbx, ubx = nlp.flat(nlp.lbw), nlp.flat(nlp.ubw)
    x0 = np.clip(nlp.flat(nlp.w0), lbx, ubx)
    sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=nlp.flat(nlp.lbg), ubg=nlp.flat(nlp.ubg))
    return sol, solver.stats(), G_all


def _kkt(nlp: _NLP, sol, G_all, names, lb_q, ub_q, scale) -> dict:
    """First-order conditions as IPOPT reports them, on the varied parameters."""
    qopt = np.asarray(sol["x"]).ravel()[:len(names)]
    lam_x = np.asarray(sol["lam_x"]).ravel()[:len(names)]
    active = [nm for nm, v, lo, hi in zip(names, qopt, lb_q, ub_q)
              if np.isclose(v, lo, atol=1e-6) or np.isclose(v, hi, atol=1e-6)]
    viol = float(np.max(np.abs(np.minimum(np.asarray(sol["g"]).ravel() - nlp.flat(nlp.lbg),
                                          0)))) if G_all.shape[0] else 0.0
    return {"bound_multipliers": {nm: float(v) for nm, v in zip(names, lam_x)},
            "objective_scale": float(scale), "active_bounds": active,
            "constraint_violation": viol}


def optimize(model: Model, objective: str, vary=("gfm.D",), bounds: dict | None = None,
             faults=("ug_sag",), t_clear: float | None = None, constraints=(), *,
             weights: dict | None = None, mu_min: float = 0.1, margin_eps: float = 1e-3,
             verify: bool = True, max_iter: int = 100, tol: float = 1e-8,
             hessian: str = "exact", energy: str | None = None,
             criterion: str | None = None) -> OptimizeResult:
    """Optimise the parameters ``vary`` for ``objective``; see the module docstring.

    ``energy`` (default: the transient energy function, as ``assess``) and ``criterion``
    (default: as ``assess``): ``max-cct`` and ``max-mu`` on the energy verdict users get are
    the nested max-min of :mod:`energyfn.design.worstcase` (any grid: machines, a machine
    slack, fault-and-trips); ``--energy paper`` (criterion ``uep``) is the simultaneous
    IPOPT problem below, as are ``min-damping`` and ``max-margin`` (which need it).

    * ``max-mu``: maximise min over faults of mu at ``t_clear``;
    * ``max-cct``: maximise min over faults of the energy CCT;
    * ``min-damping``: minimise sum_i w_i q_i (weights, default 1) s.t. mu_f >= mu_min;
    * ``max-margin``: maximise lambda_min(M(delta^s)) of (36).

    ``bounds`` maps keys to (lo, hi); a varied parameter without bounds gets one decade
    around its nominal value (D, J, K_P, K_I) or +-50 % (set-points).
    ``constraints`` may hold ``"pll-bound"`` (keep the SEP inside Omega with margin:
    M(delta^s) >= margin_eps I, which for a common ratio lambda = K_P/K_I is the bound (49))
    and ``"mu>=X"`` (mu_f >= X at t_clear for every fault).
    """
    if objective not in OBJECTIVES:
        raise ParameterError(f"unknown objective {objective!r}; use one of {one_of(OBJECTIVES)}")
    kind = check_kind(energy)
    if objective in WORST_OBJECTIVES and kind == "tef":
        cons_mu, want_pll = _parse_constraints(objective, constraints, t_clear, mu_min,
                                               model.n)
        return _worst_case(model, objective, vary, bounds, faults, t_clear, criterion,
                           verify, max_iter, cons_mu, margin_eps if want_pll else None)
    margin_note = ("max-margin is lambda_min(M(delta^s)) of (36), the same for both energy "
                   "functions; it is solved on the paper-V problem (which needs the paper's "
                   "V_cr > 0 at the start)") if objective == "max-margin" and kind == "tef" \
        else ""
    if kind == "tef" and objective == "min-damping":
        raise ParameterError("min-damping constrains mu of the paper's V at its closest UEP "
                             "(docs/method.md C16): run it with --energy paper")
    if criterion not in (None, "uep"):
        raise ParameterError(f"the paper-V optimiser differentiates criterion uep (the "
                             f"closest UEP), not {criterion!r}")
    model.require_infinite_bus("parameter optimisation", PAPER_ONLY)
    model.require_unlimited("parameter optimisation")
    faults = list(faults or [])
    if objective in ("max-mu", "min-damping") and t_clear is None:
        raise ParameterError(f"objective {objective} needs t_clear (--tc)")
    if objective in ("max-mu", "max-cct", "min-damping") and not faults:
        raise ParameterError(f"objective {objective} needs at least one fault")
    m = model
    cons_mu, want_pll = _parse_constraints(objective, constraints, t_clear, mu_min, m.n)
    names = expand_params(m, vary)
    idx = [m.param_names.index(k) for k in names]
    lb_q, ub_q = _parse_bounds(m, names, bounds)
    q0 = np.clip(m.p0[idx], lb_q, ub_q)
    ctx, nlp = _base_problem(m, names, idx, q0, lb_q, ub_q, faults)
    for val in cons_mu:
        for k in range(len(ctx.graphs)):
            nlp.con(_mu_of(ctx, k, t_clear), [val], [np.inf])
    if want_pll:
        _add_pll_bound(ctx, nlp, margin_eps)
    f_obj, scale, obj_sign = _objective(ctx, nlp, objective, t_clear, weights)
    sol, st, G_all = _solve(nlp, f_obj, hessian=hessian, max_iter=max_iter, tol=tol)
    history = [obj_sign * scale * float(v) for v in st.get("iterations", {}).get("obj", [])]
    xopt = np.asarray(sol["x"]).ravel()
    params = {nm: float(v) for nm, v in zip(names, xopt[:len(names)])}
    before = after = {}
    msg = ""
    if verify:
        before = evaluate(m, faults, t_clear)
        after = evaluate(m.with_params(params), faults, t_clear)
        if after.get("uep") is not None and np.max(np.abs(np.asarray(after["uep"])
                                                          - xopt[ctx.nlp_at["du"]])) > 1e-4:
            msg = ("the re-solved UEP selected by the default rule differs from the UEP the "
                   "optimiser tracked: the optimum is reported, but its V_cr is not the "
                   "re-evaluated one")
    msg = "; ".join(m for m in [*ctx.notes, msg, margin_note] if m)
    return OptimizeResult(status=st["return_status"], success=bool(st["success"]),
                          objective=obj_sign * scale * float(sol["f"]), params=params,
                          before=before, after=after, history=history,
                          iterations=int(st.get("iter_count", len(history))),
                          kkt=_kkt(nlp, sol, G_all, names, lb_q, ub_q, scale), message=msg)


def _worst_case(model, objective, vary, bounds, faults, t_clear, criterion, verify,
                max_iter, mu_min=(), pll=None) -> OptimizeResult:
    """max-cct / max-mu on the energy verdict (:func:`worstcase.optimize_worst`), checked
    by simulation (:func:`worstcase.verify_worst`)."""
    from ..conventions import DEFAULT_CRITERION

    criterion = criterion or DEFAULT_CRITERION
    params, start, opt, info = optimize_worst(model, objective, vary, list(faults or []),
                                              bounds=bounds, t_clear=t_clear,
                                              criterion=criterion, max_iter=max_iter,
                                              mu_min=mu_min, pll=pll)
    # before: the start the optimiser used (the nominal clipped into the bounds)
    first = model.with_params({k: float(v) for k, v in zip(params, start.q)})
    ver = verify_worst(first, model.with_params(params), faults, start, opt,
                       criterion=criterion) if verify else {}
    msgs = [info["message"]] if info["message"] else []
    if ver and ver["simulated_min_after"] < ver["simulated_min_before"] - 1e-3:
        msgs.append(f"the smallest simulated CCT fell ({1e3 * ver['simulated_min_before']:.1f}"
                    f" -> {1e3 * ver['simulated_min_after']:.1f} ms) while the energy "
                    f"objective rose: here the energy verdict does not track the simulated "
                    f"one; keep the starting parameters")
    def summary(pt, key):
        """The worst over the set: the objective, and by simulation where verified."""
        k = int(np.argmin(pt.value))
        return {"objective": float(pt.value[k]), "worst": info["faults"][k],
                "cct_simulation": ver.get("simulated_min_" + key),
                "cct_confirmed": ver.get("confirmed_" + key)}

    return OptimizeResult(status=info["status"], success=info["success"],
                          objective=float(np.min(opt.value)), params=params,
                          before=summary(start, "before"), after=summary(opt, "after"),
                          history=info["history"], iterations=info["iterations"],
                          kkt={"active_bounds": info["active"],
                               "evaluations": info.get("evaluations", 1)},
                          message="; ".join(msgs), energy_function="tef",
                          criterion=criterion, solver="slp", verification=ver)


def _tril(A) -> ca.MX:
    """Lower-triangular entries of a symmetric matrix expression (no redundant equalities)."""
    n = A.shape[0]
    return ca.vertcat(*[A[i, j] for i in range(n) for j in range(i + 1)])


def _x_tc(Gr: AssessmentGraph, p, zs, po, tc):
    return np.asarray(Gr.values(p, zs, po.dpost0, po.du0, tc)[3]).ravel()
