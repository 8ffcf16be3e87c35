"""Critical energy V_cr (eqs. 39-40), the closest UEP, the boundary of Omega, and mu (41).

docs/method.md C7-C8: eq. (39) cannot be applied literally (min over all of dOmega is -inf because V
has linear terms and Omega repeats every 2 pi). energyfn restricts dOmega to the connected
component of Omega containing the SEP, inside a box of +-pi around it, and always reports
both candidates: the UEP candidate (``criterion="uep"``, what the paper's tables use, the
default) and the boundary candidate; ``criterion="min"`` takes the lower of the two.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from .energy import EnergyFunction, check_kind, energy_function, stability_index
from .equilibria import (MAX_RAY_N, SOFT_RAYS, Equilibrium, coherent_seeds, equilibrium_at,
                         exhaustive_seeds, search_equilibria, structured_seeds, wrap)
from ..conventions import PAPER_CRITERION
from ..errors import ParameterError, Status
from ..model.model import Model, lru_memo

CACHE_SIZE = 64               # V_cr results kept per model (least recently used dropped)

MAX_ALL_PAIRS = 12          # up to this N every pair of flips is seeded
CLASSIFY_ALL_N = 60         # up to this N every equilibrium found is classified
SELECTION_RULES = ("lowest_type1_in_omega", "lowest_type1", "nearest")


@dataclass(frozen=True)
class EquilibriumInfo:
    """An equilibrium with its energy data."""

    eq: Equilibrium
    V: float
    lambda_min: float
    in_omega: bool

    @property
    def type(self) -> int:
        return self.eq.type

    @property
    def delta(self) -> np.ndarray:
        return self.eq.delta

    def as_dict(self) -> dict:
        return {"states": self.eq.states, "type": int(self.type) if self.type >= 0 else None,
                "V": float(self.V),
                "in_omega": bool(self.in_omega), "lambda_min": _finite_or_none(self.lambda_min)}


def _finite_or_none(v):
    return float(v) if v is not None and np.isfinite(v) else None


def find_equilibria(model: Model, sep: Equilibrium, *, exhaustive: bool = False,
                    energy: EnergyFunction | None = None, starts: int | None = None,
                    seed: int = 0, extra_seeds: list | None = None,
                    rule: str | None = None) -> list[EquilibriumInfo]:
    """Every equilibrium found in the angle box around the SEP, with type, V, lambda_min(M).

    The default seeds stay polynomial in N: single and pair flips, ridge points of V along
    coordinate and Hessian-eigenvector rays, and coherent shifts (all angles, and groups
    from the slowest modes, moved together; docs/method.md). ``extra_seeds`` (e.g. points of
    a fault-on trajectory) are added; ``exhaustive=True`` adds a Sobol multistart over
    [-pi, pi)^N (small systems). Sorted by V; the SEP is included (type 0).

    Up to ``CLASSIFY_ALL_N`` inverters every equilibrium is classified (eigenvalues of its
    Jacobian). Above, with a selection ``rule`` given, only those the rule needs are (in
    the rule's order, up to the first that qualifies); the others carry ``type = -1``.
    """
    E = energy or energy_function(model, sep)
    N = model.N
    classify = N <= CLASSIFY_ALL_N or rule is None
    prior = None
    if N <= MAX_ALL_PAIRS:
        seeds = structured_seeds(model, sep, E.V_delta_many, E.hess_V_delta)
    else:
        # two phases keep it polynomial: single flips and rays first, then pairs of flips
        # among the inverters that the lowest-energy single-flip equilibria move most
        seeds = structured_seeds(model, sep, E.V_delta_many, E.hess_V_delta,
                                 pair_candidates=[])
        prior = search_equilibria(model, sep, seeds, classify=False)
        Vp = E.V_delta_many(np.array([e.delta for e in prior]))
        cand = [int(np.argmax(np.abs(wrap(prior[k].delta - sep.delta))))
                for k in np.argsort(Vp) if k > 0]
        cand = list(dict.fromkeys(cand))[:MAX_ALL_PAIRS]
        seeds = structured_seeds(model, sep, pair_candidates=cand)[2 * N:]
    seeds += coherent_seeds(model, sep)
    seeds += list(extra_seeds or [])
    if exhaustive:
        seeds += exhaustive_seeds(model, sep, starts, seed)
    eqs = search_equilibria(model, sep, seeds, found=prior, classify=False)
    D = np.array([e.delta for e in eqs])
    V, lam = E.V_delta_many(D), E.lambda_min_many(D)
    out = sorted((EquilibriumInfo(eq=e, V=float(v), lambda_min=float(la), in_omega=bool(la > 0))
                  for e, v, la in zip(eqs, V, lam)), key=lambda q: q.V)
    order = range(len(out)) if classify else _rule_order(out, sep, rule)
    for k in order:
        q = out[k]
        if q.eq.type < 0:
            out[k] = replace(q, eq=equilibrium_at(model, sep, q.delta))
        if not classify and _qualifies(out[k], rule):
            break
    return out


def _rule_order(out: list[EquilibriumInfo], sep: Equilibrium, rule: str) -> list[int]:
    """Indices of ``out`` in the order a selection rule examines them."""
    if rule == "nearest":
        return sorted(range(len(out)), key=lambda k: np.linalg.norm(wrap(out[k].delta - sep.delta)))
    if rule == "lowest_type1_in_omega":
        return [k for k in range(len(out)) if out[k].in_omega]
    return list(range(len(out)))


def _qualifies(q: EquilibriumInfo, rule: str) -> bool:
    return q.type >= 1 if rule == "nearest" else q.type == 1


def closest_uep(equilibria: list[EquilibriumInfo], sep: Equilibrium,
                rule: str = "lowest_type1_in_omega") -> EquilibriumInfo | None:
    """Select the 'closest' UEP (docs/method.md C8).

    * ``lowest_type1_in_omega`` (default, what the paper used): lowest V among type-1 UEPs
      inside Omega;
    * ``lowest_type1``: lowest V among type-1 UEPs;
    * ``nearest``: smallest angle distance ||wrap(delta - delta^s)|| among UEPs.
    """
    if rule not in SELECTION_RULES:
        raise ParameterError(f"unknown UEP selection rule {rule!r}; use one of "
                             f"{', '.join(SELECTION_RULES)}")
    ueps = [q for q in equilibria if q.type >= 1]          # type -1: not classified
    if rule == "lowest_type1_in_omega":
        cand = [q for q in ueps if q.type == 1 and q.in_omega]
    elif rule == "lowest_type1":
        cand = [q for q in ueps if q.type == 1]
    else:
        cand = ueps
        return min(cand, key=lambda q: np.linalg.norm(wrap(q.delta - sep.delta)), default=None)
    return min(cand, key=lambda q: q.V, default=None)


# --------------------------------------------------------------------------------------
# boundary of Omega
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BoundaryMinimum:
    value: float | None
    point: np.ndarray | None
    certificate: str
    starts: int
    solved: int
    message: str = ""

    @property
    def status(self) -> Status:
        """``ok``: a certified IPOPT optimum; ``not_converged``: only the lowest ray point,
        an upper bound of min V on dOmega (never used as V_cr: optimistic)."""
        if self.value is None:
            return Status.no_candidate
        return Status.ok if self.solved > 0 else Status.not_converged


def _ray_boundaries(E: EnergyFunction, ds: np.ndarray, dirs: np.ndarray, tmax: float = np.pi,
                    samples: int = 48, iters: int = 40) -> list[np.ndarray]:
    """For each ray delta^s + t d, t in (0, tmax], the first point where lambda_min(M)
    crosses zero (sampling, then bisection to ~tmax/samples/2^iters), for all rays at once."""
    D = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    N = ds.size
    ts = np.linspace(0, tmax, samples + 1)[1:]
    lam = E.lambda_min_many((ds + ts[None, :, None] * D[:, None, :]).reshape(-1, N))
    outside = lam.reshape(len(D), ts.size) <= 0
    hit = np.flatnonzero(outside.any(axis=1))
    if hit.size == 0:
        return []
    k = np.argmax(outside[hit], axis=1)
    hi = ts[k]
    lo = np.where(k > 0, ts[np.maximum(k - 1, 0)], 0.0)
    Dh = D[hit]
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        inside = E.lambda_min_many(ds + mid[:, None] * Dh) > 0
        lo = np.where(inside, mid, lo)
        hi = np.where(inside, hi, mid)
    return list(ds + lo[:, None] * Dh)


def _segment_in_omega(E: EnergyFunction, a: np.ndarray, b: np.ndarray, samples: int = 100) -> bool:
    t = np.linspace(0, 1, samples)[:, None]
    return bool(np.all(E.lambda_min_many(a + t * (b - a)) > 0))


def _boundary_nlp(model: Model, E: EnergyFunction) -> ca.Function:
    """min V(delta, 0) s.t. M(delta) v = 0, v'v = 1, parametrised by (ds, p, iref, net):
    built once per model and reused for every start, SEP and parameter set. Exact Hessians
    up to MAX_ALL_PAIRS inverters; above, IPOPT's limited-memory approximation (at 50
    inverters: solver built in 0.26 s instead of 0.75 s, each solve 4x faster)."""
    key = ("domega_nlp", E.fns.kind)        # V differs per energy function
    if key in model.memo:
        return model.memo[key]
    n, N = model.n, model.N
    dl = ca.MX.sym("delta", N)
    v = ca.MX.sym("v", n)
    sz = [N + int(model.coi), model.sym.p.numel(), model.sym.iref.numel(),
          model.sym.net.numel()]
    par = ca.MX.sym("par", sum(sz))
    cut = np.cumsum([0] + sz)
    args = [par[int(a):int(b)] for a, b in zip(cut[:-1], cut[1:])]
    Vexp = E.fns.V_delta(dl, *args)
    Mexp = E.fns.M_delta(dl, *args)
    g = ca.vertcat(ca.mtimes(Mexp, v), ca.dot(v, v) - 1)
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": 200, "ipopt.tol": 1e-10}
    if N > MAX_ALL_PAIRS:
        opts["ipopt.hessian_approximation"] = "limited-memory"
    model.memo[key] = ca.nlpsol("domega", "ipopt", {"x": ca.vertcat(dl, v), "f": Vexp,
                                                   "g": g, "p": par}, opts)
    return model.memo[key]


def boundary_minimum(model: Model, sep: Equilibrium, energy: EnergyFunction | None = None, *,
                     n_random: int = 8, n_solve: int = 6, seed: int = 0) -> BoundaryMinimum:
    """min V(delta, 0) over the boundary of the SEP's component of Omega, |delta - delta^s| <= pi.

    Starts: boundary points found by bisection along rays from the SEP (so they are reached
    through Omega). Each start is refined by IPOPT on min V s.t. M(delta) v = 0, v'v = 1,
    box +-pi. An optimum counts only if lambda_min(M) = 0 there (it is on dOmega, not on a
    surface where another eigenvalue vanishes) and it is connected to the SEP through Omega:
    by the straight segment ("ray"), or through its start point ("path via start").
    """
    n, N = model.n, model.N
    if n == 0:
        return BoundaryMinimum(None, None, "no GFL inverter: Omega is the whole space", 0, 0,
                               "no GFL inverter: Omega is the whole state space, no boundary")
    E = energy or energy_function(model, sep)
    ds = sep.delta
    if E.lambda_min(ds) <= 0:
        return BoundaryMinimum(None, None, "SEP outside Omega", 0, 0,
                               "the SEP itself lies outside Omega: no certificate")
    rng = np.random.default_rng(seed)
    H = E.hess_V_delta(ds)
    _, vecs = np.linalg.eigh((H + H.T) / 2)
    # above MAX_RAY_N inverters: coordinate rays and the 16 softest eigenvectors only, and a
    # coarser scan (at 100 inverters 408 rays x 88 evaluations of M took 60 s)
    small = N <= MAX_RAY_N
    base = list(np.eye(N)) + (list(vecs.T) if small else list(vecs.T[:SOFT_RAYS]))
    dirs = [s * v for v in base for s in (1, -1)]
    dirs += list(rng.normal(size=(n_random, N)))
    starts = _ray_boundaries(E, ds, np.asarray(dirs, float), samples=48 if small else 24,
                             iters=40 if small else 30)
    if not starts:
        return BoundaryMinimum(None, None, "no boundary within +-pi", 0, 0,
                               "no point of dOmega found within the +-pi box around the SEP")
    Vs = E.V_delta_many(np.asarray(starts))
    starts = [starts[k] for k in np.argsort(Vs, kind="stable")]

    solver = _boundary_nlp(model, E)
    pval = np.concatenate([E.ds, sep.p, sep.iref, sep.net])
    lbx = np.concatenate([ds - np.pi, -2 * np.ones(n)])
    ubx = np.concatenate([ds + np.pi, 2 * np.ones(n)])
    best: tuple[float, np.ndarray, str] | None = None
    solved = 0
    # the NLP dominates at scale (8 s per start at 100 inverters): two starts there
    for st in starts[:n_solve if N <= MAX_RAY_N else min(n_solve, 2)]:
        w, V_ = np.linalg.eigh(E.M(st))
        x0 = np.concatenate([st, V_[:, 0]])
        sol = solver(x0=x0, p=pval, lbx=lbx, ubx=ubx, lbg=0, ubg=0)
        if not solver.stats()["success"]:
            continue
        d_opt = np.asarray(sol["x"]).ravel()[:N]
        lam = np.linalg.eigvalsh(E.M(d_opt))
        scale = 1 + np.max(np.abs(lam))
        if abs(lam[0]) > 1e-6 * scale:
            continue                       # another eigenvalue vanished there: not dOmega
        inner_opt = ds + (1 - 1e-6) * (d_opt - ds)
        inner_st = ds + (1 - 1e-6) * (st - ds)
        if _segment_in_omega(E, ds, inner_opt):
            cert = "ray"
        elif _segment_in_omega(E, inner_st, inner_opt):
            cert = "path via start"
        else:
            continue
        solved += 1
        val = E.V_delta(d_opt)
        if best is None or val < best[0]:
            best = (val, d_opt, cert)
    if best is None:
        # fall back to the best ray point itself: on dOmega and reached through Omega
        st = starts[0]
        return BoundaryMinimum(E.V_delta(st), st, "ray bisection (no certified NLP optimum)",
                               len(starts), 0,
                               "IPOPT gave no certified optimum; reporting the lowest ray point")
    return BoundaryMinimum(best[0], best[1], f"IPOPT, connected to SEP by {best[2]}",
                           len(starts), solved)


# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CriticalEnergy:
    value: float | None
    criterion: str
    V_uep: float | None
    uep: EquilibriumInfo | None
    V_boundary: float | None
    boundary_point: np.ndarray | None
    active: str | None                      # which candidate eq. (39) picks (the lower one)
    equilibria: list[EquilibriumInfo] = field(default_factory=list)
    boundary: BoundaryMinimum | None = None
    messages: tuple[str, ...] = ()
    sep_lambda_min: float | None = None
    sep_x: np.ndarray | None = None         # the SEP (state) the candidates belong to
    energy_function: str | None = None      # the energy function the values are of (C18)

    @property
    def certified(self) -> bool:
        return self.value is not None

    def to_dict(self, state_names) -> dict:
        N = len(state_names) // 2
        names = state_names[:N]
        return {
            "V_cr": _finite_or_none(self.value), "criterion": self.criterion,
            "energy_function": self.energy_function,
            "V_uep": _finite_or_none(self.V_uep),
            "uep": ({k: float(v) for k, v in zip(names, self.uep.delta)} if self.uep else None),
            "uep_type": int(self.uep.type) if self.uep else None,
            "V_boundary": _finite_or_none(self.V_boundary),
            "boundary_point": ({k: float(v) for k, v in zip(names, self.boundary_point)}
                               if self.boundary_point is not None else None),
            "boundary_certificate": self.boundary.certificate if self.boundary else None,
            "active": self.active,
            "messages": list(self.messages),
            "equilibria": [q.as_dict() for q in self.equilibria],
        }


def critical_energy(model: Model, sep: Equilibrium, criterion: str = PAPER_CRITERION, *,
                    rule: str = "lowest_type1_in_omega", exhaustive: bool = False,
                    energy: EnergyFunction | None = None,
                    equilibria: list[EquilibriumInfo] | None = None,
                    boundary: bool | None = None) -> CriticalEnergy:
    """V_cr by the UEP candidate (``"uep"``, default) or eq. (39) literally (``"min"``).

    ``boundary=None`` (default) computes the dOmega candidate only where it is used
    (criterion ``min``, or no UEP candidate to take); ``boundary=True`` always computes it,
    so both candidates are reported (``energyfn vcr``, the paper study); ``boundary=False``
    never does. ``active`` names the lower candidate.
    """
    if criterion not in ("uep", "min"):
        raise ParameterError(f"unknown criterion {criterion!r}; use 'uep' or 'min' (the "
                             f"fault-dependent 'cuep' needs a fault: energyfn.analyse_fault)")
    def build():
        E = energy or energy_function(model, sep)
        out = _critical_energy(model, sep, criterion, rule, exhaustive, E, equilibria,
                               boundary)
        return replace(out, sep_x=sep.x.copy(), energy_function=E.fns.kind)

    if equilibria is not None:
        return build()
    # one V_cr per post-fault network, parameters and energy function (LRU-bounded: sweeps
    # make many)
    kind = energy.fns.kind if energy is not None else check_kind(None)
    key = (sep.x.tobytes(), sep.p.tobytes(), sep.iref.tobytes(), sep.net.tobytes(), criterion,
           rule, exhaustive, boundary, kind)
    return lru_memo(model.memo, "critical_energy", key, build, CACHE_SIZE)


def _critical_energy(model, sep, criterion, rule, exhaustive, energy, equilibria, boundary):
    E = energy or energy_function(model, sep)
    msgs = []
    lam_sep = E.lambda_min(sep.delta)
    eqs = equilibria if equilibria is not None else find_equilibria(
        model, sep, exhaustive=exhaustive, energy=E, rule=rule)
    uep = closest_uep(eqs, sep, rule)
    V_uep = uep.V if uep else None
    if uep is None:
        msgs.append(f"no UEP satisfies the selection rule '{rule}'")
    if boundary is None:
        boundary = criterion == "min" or uep is None
    bm = boundary_minimum(model, sep, E) if boundary else None
    V_b = bm.value if bm else None
    if bm and bm.message:
        msgs.append(bm.message)
    # an uncertified dOmega value is an upper bound of the minimum: reported, never a V_cr
    V_b_use = V_b if bm is not None and bm.status is Status.ok else None
    if bm is not None and bm.status is Status.not_converged:
        msgs.append("the dOmega candidate is not a certified minimum (an upper bound): it is "
                    "not used as V_cr")
    if model.n and lam_sep <= 0:
        msgs.append("the SEP lies outside Omega (lambda_min(M(delta^s)) <= 0): no certificate")
        return CriticalEnergy(None, criterion, V_uep, uep, V_b,
                              bm.point if bm else None, None, eqs, bm, tuple(msgs), lam_sep)
    cands = {k: v for k, v in (("uep", V_uep), ("boundary", V_b)) if v is not None}
    active = min(cands, key=cands.get) if cands else None
    if criterion == "uep":
        value = V_uep
        if value is None and V_b_use is not None:
            value = V_b_use
            msg = f"no UEP satisfies '{rule}': V_cr falls back to the boundary candidate"
            msgs.append(msg)
            warnings.warn(msg, stacklevel=2)
    elif bm is not None and bm.status is Status.not_converged:
        value = None            # eq. (39) needs the minimum over dOmega, not an upper bound
    else:
        value = cands[active] if active else None
    if value is None:
        msgs.append("no candidate for V_cr: no certificate")
    elif value <= 0:
        msgs.append(f"V_cr = {value:.4g} <= 0 certifies nothing (V dips below 0 near the "
                    f"SEP, docs/method.md C4): uncertified")
        value = None
    return CriticalEnergy(value, criterion, V_uep, uep, V_b, bm.point if bm else None, active,
                          eqs, bm, tuple(msgs), lam_sep)


__all__ = ["critical_energy", "find_equilibria", "closest_uep", "boundary_minimum",
           "stability_index", "CriticalEnergy", "EquilibriumInfo", "BoundaryMinimum"]
