"""Gains that raise the worst energy CCT (or mu) over a set of contingencies, on the energy
verdict users get (the transient energy function with ``pebs-cuep`` by default; docs/method.md
C26, C27), verified by simulation.

Formulation: **nested**, a max-min by sequential linear programming in a trust region
(C27). The decision vector is the varied parameters q, scaled to [0, 1] by their bounds.
At each iterate every contingency's energy CCT (or mu) and its exact gradient come from
:func:`energyfn.design.sensitivity.sensitivity`; the step maximises the worst linearised
value within the box and a trust radius (an LP), and is taken where the true worst value
rises by at least a tenth of the predicted rise. Nested rather than simultaneous (the
paper-V optimiser's): the exit point of the default criterion is located by basin tests,
not by an equation an NLP could hold, and every iterate is a full verdict, so what is
optimised is what ``assess`` says at every step. A step into a verdict that is
uncertified, or whose objective is not differentiable (an exit by Omega or a slip, a
switch of V_cr's source or UEP), is refused like a poor one and the radius shrinks.

A start whose worst contingency has a zero gradient in every varied parameter is reported as
such and not walked to the bounds; a start where some contingency's objective has no
derivative is refused with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConvergenceError, EnergyfnError, ParameterError, in_words
from ..model.model import Model, lru_memo
from ..simulation.scenario import resolve_fault
from .params import DesignParam, design_params, values
from .sensitivity import fault_on_horizon, sensitivity

WORST_OBJECTIVES = ("max-cct", "max-mu")
_WHAT = {"max-cct": "energy CCT", "max-mu": "mu"}
FLAT = 1e-6             # a worst-case gradient below this (objective units over the box): flat
CONS_TOL = 1e-9         # a constraint c >= 0 holds at c >= -CONS_TOL


@dataclass(frozen=True)
class _Point:
    """The verdict at one q: per contingency the objective's value and gradient in q."""

    q: np.ndarray
    value: np.ndarray           # (n_faults,)
    grad: np.ndarray            # (n_faults, n_q); NaN where not differentiable
    why: tuple[str, ...]        # per contingency: why there is no gradient ("" if there is)
    cons: np.ndarray = field(default_factory=lambda: np.zeros(0))   # constraints, >= 0 holds
    cgrad: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    cnames: tuple[str, ...] = ()


def default_bounds(dps: list[DesignParam], p0, bounds: dict | None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) per parameter: ``bounds`` by name or key (``gfm.D`` bounds every GFM
    inverter's D), else a decade around the nominal for gains and inertias, +-50 % else."""
    lo, hi = np.full(len(dps), np.nan), np.full(len(dps), np.nan)
    for key, (a, b) in (bounds or {}).items():
        hit = [k for k, d in enumerate(dps) if _matches(key, d.name)]
        if not hit:
            raise ParameterError(f"--bounds {key}: not a varied parameter (--vary "
                                 f"{','.join(d.name for d in dps)}); a bound on it would be "
                                 f"ignored")
        lo[hit], hi[hit] = a, b
    for k, d in enumerate(dps):
        v = d.value(p0)
        gain = d.name.split(".")[1] in ("D", "J", "H", "KP", "KI")
        a, b = ((v / 10, v * 10) if v > 0 else (0.0, 1.0)) if gain else \
            (v - 0.5 * abs(v), v + 0.5 * abs(v))
        lo[k] = a if np.isnan(lo[k]) else lo[k]
        hi[k] = b if np.isnan(hi[k]) else hi[k]
        if not lo[k] < hi[k]:
            raise ParameterError(f"{d.name} has no range to vary in ({lo[k]:g} to {hi[k]:g}: "
                                 f"its nominal value is {v:g}); give --bounds {d.name}=lo:hi")
    return lo, hi


def _matches(key: str, name: str) -> bool:
    """``gfm.D`` matches ``gfm2.D``; ``sg.H`` matches ``sg1.H``; a name matches itself."""
    kind, attr = key.split(".", 1) if "." in key else (key, "")
    nk, na = name.split(".", 1)
    return key == name or (attr == na and nk.rstrip("0123456789") == kind)


class _Verdicts:
    """The objective of every contingency at q, with gradients, memoised on q."""

    def __init__(self, model: Model, dps, faults, objective, t_clear, criterion, energy,
                 mu_min=(), pll: float | None = None):
        self.model, self.dps, self.faults = model, dps, faults
        self.objective, self.t_clear = objective, t_clear
        self.criterion, self.energy = criterion, energy
        self.mu_min, self.pll = tuple(mu_min), pll       # constraints: mu_f >= X, Omega
        self._memo: dict[bytes, _Point] = {}
        self.calls = 0

    def at(self, q: np.ndarray) -> _Point:
        key = np.asarray(q, float).tobytes()
        if key not in self._memo:
            self._memo[key] = self._evaluate(np.asarray(q, float))
        return self._memo[key]

    def _evaluate(self, q) -> _Point:
        self.calls += 1
        m = self.model.with_params({d.name: float(v) for d, v in zip(self.dps, q)})
        vals, grads, why = [], [], []
        cons, cgrad, cnames = [], [], []
        tc = self.t_clear if self.t_clear is not None else 0.0
        for f in self.faults:
            s = sensitivity(m, f, tc, [d.name for d in self.dps], criterion=self.criterion,
                            energy=self.energy, probe=False)
            v, d = (s.cct_energy, s.d_cct_energy) if self.objective == "max-cct" else \
                (s.mu, s.d_mu)
            reason = ""
            g = np.array([np.nan if d[k] is None else d[k] for k in s.params], float)
            if v is None:
                if self.objective == "max-cct":   # no exit within the horizon: capped there,
                    v, g = fault_on_horizon(tc), np.zeros(len(s.params))    # flat
                else:
                    raise ConvergenceError(f"mu of {in_words(f)} is no margin at t_c = "
                                           f"{tc:g} s: {s.message}")
            if not np.isfinite(g).all():
                reason = s.message or "; ".join(s.not_differentiable.values()) or \
                    "its derivative is not defined"
            vals.append(v)
            grads.append(g)
            why.append(reason)
            for x in self.mu_min:           # mu_f >= x at t_c (no margin: violated)
                dm = np.array([np.nan if s.d_mu[k] is None else s.d_mu[k]
                               for k in s.params], float)
                cons.append(-np.inf if s.mu is None else s.mu - x)
                cgrad.append(dm)
                cnames.append(f"mu >= {x:g} for {f.name}")
        if self.pll is not None:            # M(delta^s) >= eps I: lambda_min - eps >= 0
            lam, dlam = omega_margin(m, self.dps)
            cons.append(lam - self.pll)
            cgrad.append(dlam)
            cnames.append(f"lambda_min(M(delta^s)) >= {self.pll:g}")
        n = len(self.dps)
        return _Point(q, np.array(vals, float), np.array(grads), tuple(why),
                      np.array(cons, float), np.array(cgrad, float).reshape(-1, n),
                      tuple(cnames))


def omega_margin(model: Model, dps) -> tuple[float, np.ndarray]:
    """lambda_min(M(delta^s)) of (36) at the pre-fault SEP and its exact gradient in the
    design parameters: v'(dM)v for the eigenvector v of the smallest eigenvalue, through
    the SEP by the implicit function theorem (the same M for both energy functions)."""
    from ..analysis.energy import build_energy, energy_reference
    from ..analysis.equilibria import find_sep

    if model.n == 0:
        raise ParameterError("the pll-bound constraint needs at least one GFL inverter")
    sep = find_sep(model)
    fns, L = build_energy(model, "tef"), model.layout
    M0 = np.asarray(fns.M_delta(sep.delta, energy_reference(model, sep), sep.p, sep.iref,
                                sep.net))
    w, V = np.linalg.eigh((M0 + M0.T) / 2)
    z0 = np.concatenate([sep.delta, sep.iref] + ([[sep.x[model.N]]] if model.coi else []))
    F = lru_memo(model.memo, "omega_margin", model.net0.tobytes(),
                 lambda: _omega_margin_function(model, fns), 4)
    J, Rz, Rp = (np.asarray(a) for a in F(z0, sep.p, V[:, 0]))
    tot = J[0, :L.n_z] @ -np.linalg.solve(Rz, Rp) + J[0, L.n_z:]
    return float(w[0]), np.array([tot[dp.index] * dp.scale for dp in dps])


def _omega_margin_function(model: Model, fns):
    """(z_s, p, v) -> d(v'M(delta^s)v)/d(z_s, p) and the SEP residual's Jacobians; built
    once per model and network."""
    import casadi as ca

    L = model.layout
    z, p, v = ca.MX.sym("z", L.n_z), ca.MX.sym("p", L.n_p), ca.MX.sym("v", model.n)
    net = ca.DM(model.net0)
    d, iref = z[L.sep("delta")], z[L.sep("iref")]
    lam = ca.mtimes([v.T, fns.M_delta(d, ca.vertcat(d, z[L.sep("w_s")]), p, iref, net), v])
    r = model.sep_residual(z, p, net)[0]
    return ca.Function("omega_margin", [z, p, v], [ca.jacobian(lam, ca.vertcat(z, p)),
                                                    ca.jacobian(r, z), ca.jacobian(r, p)])


def optimize_worst(model: Model, objective: str, vary, faults, *, bounds: dict | None = None,
                   t_clear: float | None = None, criterion: str | None = None,
                   energy: str | None = None, max_iter: int = 30, tol: float = 1e-4,
                   mu_min=(), pll: float | None = None):
    """Maximise the worst energy CCT (``max-cct``) or mu at ``t_clear`` (``max-mu``) over
    ``faults`` by the parameters ``vary``, subject to mu_f >= x at ``t_clear`` for each x
    of ``mu_min`` and every fault, and lambda_min(M(delta^s)) >= ``pll`` (the constraints
    of the paper-V optimiser); returns (params, start, optimum, info) with the designer's
    parameter values, the verdicts at the start and the optimum, and the solver's account
    (status, iterations, history, active bounds, message)."""
    from ..conventions import DEFAULT_CRITERION

    if objective not in WORST_OBJECTIVES:
        raise ParameterError(f"objective {objective!r} on the energy verdict: use max-cct or "
                             f"max-mu (min-damping and max-margin: --energy paper)")
    if objective == "max-mu" and t_clear is None:
        raise ParameterError("max-mu needs t_clear (--tc)")
    if not faults:
        raise ParameterError(f"{objective} needs at least one fault")
    faults = [resolve_fault(model, f) for f in faults]
    dps = design_params(model, vary)
    lo, hi = default_bounds(dps, model.p0, bounds)
    q0 = np.clip(values(dps, model.p0), lo, hi)
    if mu_min and t_clear is None:
        raise ParameterError("mu constraints need t_clear (--tc)")
    ev = _Verdicts(model, dps, faults, objective, t_clear, criterion or DEFAULT_CRITERION,
                   energy, mu_min, pll)
    start = ev.at(q0)
    _require_gradients(start, faults)
    bad = [f"{nm} ({c:.4g} short)" for nm, c in zip(start.cnames, -start.cons) if not c <= 0]
    if bad:
        raise ConvergenceError(f"the starting point violates the constraints: "
                               f"{'; '.join(bad)}")
    scale = max(float(np.min(start.value)), 1e-3)
    worst0 = int(np.argmin(start.value))
    names = [d.name for d in dps]
    if np.max(np.abs(start.grad[worst0] * (hi - lo))) < FLAT * scale:
        return (dict(zip(names, map(float, q0))), start, start,
                dict(status="flat", success=False, iterations=0, history=[float(scale)],
                     active=[], evaluations=ev.calls, faults=[f.name for f in faults],
                     message=_flat(objective, faults[worst0], start.value[worst0],
                                   t_clear)))
    opt, info = _trust_region(ev, start, lo, hi, scale, faults, max_iter, tol)
    active = [nm for nm, v, a, b in zip(names, opt.q, lo, hi)
              if np.isclose(v, a, rtol=1e-6) or np.isclose(v, b, rtol=1e-6)]
    return (dict(zip(names, map(float, opt.q))), start, opt,
            dict(info, active=active, evaluations=ev.calls, faults=[f.name for f in faults]))


def _flat(objective: str, fault, value: float, t_clear) -> str:
    """Why nothing is optimised: the worst contingency's objective has no slope."""
    unit = " s" if objective == "max-cct" else ""
    capped = objective == "max-cct" and value >= fault_on_horizon(t_clear or 0.0)
    return (f"the worst {_WHAT[objective]} ({in_words(fault)}, {value:.4g}{unit}) does not "
            f"change with the varied parameters (zero gradient at the start"
            + ("; no exit up to the fault-on horizon: capped there" if capped else "")
            + "): nothing to optimise")


def _try(ev: _Verdicts, q) -> tuple[_Point | None, str]:
    """The verdicts at a trial q, and why the step there is refused ("" if it is not): a
    contingency without a derivative or a certificate, or a violated constraint."""
    try:
        new = ev.at(q)
    except (EnergyfnError, RuntimeError, np.linalg.LinAlgError) as exc:
        return None, str(exc).splitlines()[-1] if str(exc) else repr(exc)
    return new, next((y for y in new.why if y), "") or next(
        (f"it violates {nm}" for nm, c in zip(new.cnames, new.cons) if not c >= -CONS_TOL), "")


def _trust_region(ev: _Verdicts, start: _Point, lo, hi, scale, faults, max_iter: int,
                  tol: float):
    """Sequential linear programming with a trust region on the max-min: at u (q scaled to
    [0, 1]) the step d maximises t s.t. v_f + g_f' W d >= t for every contingency, within
    the box and |d| <= r; a step is taken where the worst value rises by at least a tenth
    of the predicted rise, else r shrinks. A step into an uncertified verdict, or one whose
    objective is not differentiable, is refused like a poor one (said)."""
    from scipy.optimize import linprog

    w = hi - lo
    u, cur, r = (start.q - lo) / w, start, 0.25
    history, refused, status = [float(np.min(start.value))], [], "max_iter"
    for _ in range(max_iter):
        n = u.size
        A = np.hstack([-(cur.grad * w) / scale, np.ones((len(faults), 1))])
        b = cur.value / scale
        if cur.cons.size:                   # linearised constraints: c + g'W d >= 0
            A = np.vstack([A, np.hstack([-(cur.cgrad * w), np.zeros((cur.cons.size, 1))])])
            b = np.r_[b, cur.cons]
        bnd = [(max(-r, -ui), min(r, 1 - ui)) for ui in u] + [(None, None)]
        lp = linprog(np.r_[np.zeros(n), -1.0], A_ub=A, b_ub=b, bounds=bnd, method="highs")
        if not lp.success:
            status = f"the step's linear programme failed ({lp.message})"
            break
        d, pred = lp.x[:n], lp.x[-1] - np.min(cur.value) / scale
        if pred < tol:
            status = "converged (no ascent direction within the trust region)"
            break
        new, why = _try(ev, lo + (u + d) * w)
        gain = -np.inf if why else (np.min(new.value) - np.min(cur.value)) / scale
        if why:
            refused.append(why)
        if gain >= 0.1 * pred:
            u, cur = u + d, new
            history.append(float(np.min(cur.value)))
            if gain >= 0.75 * pred and np.max(np.abs(d)) >= 0.99 * r:
                r = min(2 * r, 1.0)
        else:
            r /= 4
            if r < 1e-3:
                status = "converged (the trust region shrank below 1e-3 of the box)"
                break
    msg = ""
    if refused:
        msg = (f"{len(refused)} step(s) refused where the verdict had no derivative or no "
               f"certificate (first: {refused[0]})")
    return cur, dict(status=status, success=status.startswith("converged"),
                     iterations=len(history) - 1, history=history, message=msg)


def _require_gradients(p: _Point, faults) -> None:
    """Every contingency's objective differentiable at the start, else refused with why."""
    for f, why in zip(faults, p.why):
        if why:
            raise ConvergenceError(f"the objective of {in_words(f)} is not differentiable at "
                                   f"the starting point: {why}")


__all__ = ["WORST_OBJECTIVES", "optimize_worst", "default_bounds"]


def verify_worst(before: Model, after: Model, faults, start: _Point, opt: _Point, *,
                 criterion: str | None = None) -> dict:
    """The independent check of a max-min result: per contingency the simulated CCT before
    and after (cct_simulation's bisection, a fresh simulator on each model) beside the
    objective (``value_*``: the energy CCT, or mu), and the confirmed CCT of the worst
    contingency by simulation, before and after. (The re-screen of the grid is the command
    line's: a workflow.)"""
    from ..verdict.cct import critical_clearing_time

    CCT_T_MAX = 2.0         # cct_simulation's largest t_c: None means stable there
    faults = [resolve_fault(before, f) for f in faults]
    rows = []
    for k, f in enumerate(faults):
        sb, sa = (critical_clearing_time(m, f, "simulation").cct_simulation
                  for m in (before, after))
        rows.append({"fault": f.name, "value_before": float(start.value[k]),
                     "value_after": float(opt.value[k]), "simulated_before": sb,
                     "simulated_after": sa})
    capped = lambda v: CCT_T_MAX if v is None else v  # noqa: E731 (stable at the cap)
    k = int(np.argmin([capped(r["simulated_before"]) for r in rows]))
    conf = [critical_clearing_time(m, faults[k], "energy", confirm=True,
                                   criterion=criterion).cct_confirmed for m in (before, after)]
    out = {"rows": rows, "worst": faults[k].name, "confirmed_before": conf[0],
           "confirmed_after": conf[1],
           "simulated_min_before": min(capped(r["simulated_before"]) for r in rows),
           "simulated_min_after": min(capped(r["simulated_after"]) for r in rows)}
    return out
