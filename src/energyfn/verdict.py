"""The stability verdict: first exit of the fault-on trajectory, the controlling UEP, and a
certified neighbourhood of the post-fault SEP that turns a post-fault simulation into a proof.

* **First exit** (docs/method.md, convention C10). The estimate of the region of attraction
  is the connected component of {V < V_cr} that contains the SEP, intersected with the SEP's
  component of Omega. A continuous fault-on trajectory is inside it at t_c only if it never
  left it on [0, t_c]: V(x_f(t)) < V_cr, lambda_min(M(delta_f(t))) > 0 and no angle has
  turned by pi, for every t <= t_c. So "predicted stable at t_c" <=> t_c < t_exit, and the
  energy CCT is t_exit. V(t_c) alone can be far below V_cr after a slip (V has linear terms).
* **Controlling UEP** (``criterion="cuep"``, C14): the exit point of the fault-on trajectory
  (first maximum of the potential energy V(delta_f(t), 0)), the reduced angle flow of the
  post-fault system from there to its point of minimum mismatch, then Newton to the UEP.
* **Local certificate** (C11). V is not a Lyapunov function of this model: the exact dV/dt
  is positive on a large part of {V < V_cr} (measured: 43 % of random points of the bundled
  case). A quadratic Lyapunov function y'Py of the linearisation at the post-fault SEP,
  with the level c where its *exact* nonlinear derivative 2 y'P f(x_s + y) first turns
  non-negative (rays plus an IPOPT refinement, then a safety factor), gives an ellipsoid
  that is forward invariant and inside the region of attraction. A post-fault simulation
  that reaches it has proved stability; ``confirm`` runs exactly that, and stops there.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.linalg import solve_continuous_lyapunov
from scipy.optimize import brentq

from .conventions import CRITERIA, DEFAULT_CRITERION
from .critical import CriticalEnergy, critical_energy
from .energy import EnergyFunction
from .equilibria import Equilibrium, solve_equilibrium, wrap
from .errors import NumericalError
from .model import Model
from .simulate import EXPAND_MAX_N, Scenario, Simulator, energy_along


# --------------------------------------------------------------------------------------
# dense fault-on trajectory and its first exit
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FaultOn:
    """The fault-on trajectory sampled densely, with the post-fault energy data along it."""

    t: np.ndarray
    x: np.ndarray                   # (len(t), nx)
    V: np.ndarray                   # post-fault V
    dV: np.ndarray                  # exact dV/dt along the fault-on flow (grad V . f_fault)
    lambda_min: np.ndarray          # lambda_min(M(delta)) (+inf without GFL)
    slip: np.ndarray                # max_i |delta_i - delta_i^s| (post-fault SEP)

    def state_at(self, sim: Simulator, sc: Scenario, t: float) -> np.ndarray:
        """x_f(t), integrated exactly from the nearest earlier sample."""
        k = int(np.searchsorted(self.t, t, side="right") - 1)
        dt = t - self.t[k]
        if dt <= 1e-15:
            return self.x[k].copy()
        return sim.integrate(self.x[k], dt, sc.p_fault, sc.sep_pre.iref, sc.net_fault, 1)[1][-1]


def fault_on(sim: Simulator, sc: Scenario, E: EnergyFunction, t_max: float, *,
             chunk: float = 0.1, points: int = 100, stop_slip: float = np.pi,
             stop_V: float | None = None) -> FaultOn:
    """Integrate the fault-on system from the pre-fault SEP up to ``t_max`` (1 ms samples).

    Stops early once an angle has turned by ``stop_slip`` and (if given) V >= ``stop_V``
    (``stop_slip=inf``: on V alone): nothing after the first exit changes a verdict.
    """
    iref = sc.sep_pre.iref
    x = sc.sep_pre.x.copy()
    ts, xs = [np.array([0.0])], [x[None, :]]
    t0 = 0.0
    N = sim.model.N
    ds = sc.sep_post.delta
    while t0 < t_max - 1e-12:
        T = min(chunk, t_max - t0)
        tt, xx = sim.integrate(x, T, sc.p_fault, iref, sc.net_fault, points)
        ts.append(t0 + tt)
        xs.append(xx)
        x = xx[-1]
        t0 += T
        turned = (not np.isfinite(stop_slip)) or np.max(np.abs(xx[:, :N] - ds)) > stop_slip
        reached = stop_V is None or np.max(sim.model.many(E.fns.V, xx, *E._bound)[0]) >= stop_V
        if turned and reached:
            break
    t = np.concatenate(ts)
    X = np.vstack(xs)
    V, lam, _ = energy_along(E, X, with_rmax=False)
    b = E._bound
    model = sim.model
    G = model.many(E.fns.grad_V, X, *b)[0][:, :, 0]
    F = model.many(model.f, X, sc.p_fault, iref, sc.net_fault)[0][:, :, 0]
    dV = np.sum(G * F, axis=1)
    slip = np.max(np.abs(X[:, :N] - ds), axis=1)
    if not (np.all(np.isfinite(V)) and np.all(np.isfinite(dV))):
        raise NumericalError("V or dV/dt along the fault-on trajectory is not finite")
    return FaultOn(t, X, V, dV, lam, slip)


@dataclass(frozen=True)
class Exit:
    """First exit of the fault-on trajectory from the certified estimate."""

    t: float | None                 # None: no exit up to the end of the trajectory
    reason: str                     # "V_cr" | "omega" | "slip" | "none"
    t_end: float                    # how far the trajectory was searched

    @property
    def message(self) -> str:
        return {"V_cr": "V reaches V_cr on the fault-on trajectory",
                "omega": "the fault-on trajectory leaves the damping region Omega",
                "slip": "an angle turns by pi during the fault",
                "none": f"the fault-on trajectory stays inside up to {self.t_end:.3g} s"
                }[self.reason]


def first_exit(fo: FaultOn, V_cr: float, *, require_omega: bool = True,
               slip: float = np.pi) -> Exit:
    """Earliest t where V reaches V_cr (cubic Hermite root with the exact dV/dt), or the
    trajectory leaves Omega / turns an angle by ``slip`` (the last sample before, 1 ms)."""
    t = fo.t
    cands = []
    k = _first(fo.V >= V_cr)
    if k is not None:
        cands.append((_hermite_root(fo, k, V_cr) if k > 0 else 0.0, "V_cr"))
    if require_omega:
        k = _first(fo.lambda_min <= 0)
        if k is not None:
            cands.append((t[max(k - 1, 0)], "omega"))
    k = _first(fo.slip > slip)
    if k is not None:
        cands.append((t[max(k - 1, 0)], "slip"))
    if not cands:
        return Exit(None, "none", float(t[-1]))
    tx, why = min(cands)
    return Exit(float(tx), why, float(t[-1]))


def _first(mask: np.ndarray) -> int | None:
    k = int(np.argmax(mask))
    return k if mask[k] else None


def _hermite_root(fo: FaultOn, k: int, level: float) -> float:
    h = fo.t[k] - fo.t[k - 1]
    v0, v1 = fo.V[k - 1], fo.V[k]
    d0, d1 = fo.dV[k - 1] * h, fo.dV[k] * h

    def herm(s):
        return ((2 * s**3 - 3 * s**2 + 1) * v0 + (s**3 - 2 * s**2 + s) * d0
                + (-2 * s**3 + 3 * s**2) * v1 + (s**3 - s**2) * d1 - level)

    if herm(0.0) * herm(1.0) > 0:
        return float(fo.t[k - 1])
    return float(fo.t[k - 1] + h * brentq(herm, 0.0, 1.0, xtol=1e-12))


# --------------------------------------------------------------------------------------
# controlling UEP
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ControllingUEP:
    eq: Equilibrium | None
    V: float | None
    t_exit_point: float | None      # time of the exit point on the fault-on trajectory
    message: str = ""
    V_exit: float | None = None     # potential energy V(delta, 0) at the exit point (PEBS)


FLOW_POINTS = 200


def _angle_flow(model: Model):
    """CVODES integrator of the reduced angle flow d(delta)/ds = omega_b [K_P u_q; dP/(D+J)]
    of the post-fault system (the overdamped limit of (10) and (13): the same equilibria),
    with FLOW_POINTS outputs, and the mapped mismatch norm. Built once per symbolic model."""
    key = "angle_flow"
    if key not in model.memo:
        n, m, N = model.n, model.m, model.N
        d = ca.MX.sym("d", N)
        npar = model.p0.size + 2 * n + model.net0.size
        P = ca.MX.sym("P", npar + 1)
        p = P[1:1 + model.p0.size]
        iref = P[1 + model.p0.size:1 + model.p0.size + 2 * n]
        net = P[1 + model.p0.size + 2 * n:]
        r = model.eq_residual.call([d, p, iref, net], True, False)[0]     # inlined
        KP = p[2 * n:3 * n]
        J = p[4 * n + 2 * m:4 * n + 3 * m]
        D = p[4 * n + 3 * m:4 * n + 4 * m]
        # 1/(D + J): the overdamped 1/D where D dominates, finite for D = 0 (any positive
        # diagonal scaling keeps the equilibria)
        sM = 1 / (D + J)
        scale = ca.vertcat(KP, sM) if n and m else (KP if n else sM)
        ode = P[0] * model.omega_b * scale * r
        grid = np.linspace(0, 1, FLOW_POINTS + 1)[1:].tolist()
        F = ca.integrator("angle_flow", "cvodes", {"x": d, "p": P, "ode": ode}, 0.0, grid,
                          {"abstol": 1e-9, "reltol": 1e-7, "max_num_steps": 20000,
                           "expand": model.N <= EXPAND_MAX_N})
        rn = ca.Function("rnorm", [d, P], [ca.norm_2(r)]).map(FLOW_POINTS)
        # the basin test needs only the end point (one output, looser tolerances)
        F1 = ca.integrator("angle_flow_end", "cvodes", {"x": d, "p": P, "ode": ode}, 0.0,
                           [1.0], {"abstol": 1e-7, "reltol": 1e-5, "max_num_steps": 20000,
                                  "expand": model.N <= EXPAND_MAX_N})
        model.memo[key] = (F, rn, F1)
    return model.memo[key]


def _flow(model: Model, sep: Equilibrium, d0: np.ndarray, span: float):
    F, rn, _ = _angle_flow(model)
    pv = np.concatenate([[span], sep.p, sep.iref, sep.net])
    try:
        D = np.asarray(F(x0=d0, p=pv)["xf"])
    except RuntimeError:
        return None, None
    return D, np.asarray(rn(D, pv)).ravel()


def _returns(model: Model, sep: Equilibrium, d0: np.ndarray, span: float = 1.0) -> bool:
    """The reduced angle flow from d0 ends at the SEP itself (not a 2 pi copy)."""
    F1 = _angle_flow(model)[2]
    try:
        end = np.asarray(F1(x0=d0, p=np.concatenate([[span], sep.p, sep.iref, sep.net]))["xf"])
    except RuntimeError:
        return False
    return bool(np.max(np.abs(end[:, -1] - sep.delta)) < 0.1)


def controlling_uep(sim: Simulator, sc: Scenario, E: EnergyFunction, fo: FaultOn, *,
                    tol: float = 1e-4, span: float = 0.5) -> ControllingUEP:
    """The UEP whose stable manifold the fault-on trajectory crosses (docs/method.md C14).

    1. exit point: the first time the fault-on angles leave the basin of the SEP of the
       reduced angle flow (post-fault), found on the samples and refined by bisection;
    2. from the last point inside and the first point outside, the reduced flow runs close
       to the stable manifold of the controlling UEP: its point of minimum mismatch
       ||r(delta)|| (the minimum gradient point) is taken from each;
    3. Newton from those points; the first that converges to an equilibrium with at least
       one unstable mode is the controlling UEP.
    """
    model = sim.model
    N = model.N
    sep = sc.sep_post
    # coarse pass every 50 samples (50 ms), then the samples in between, every 5
    coarse = list(range(0, fo.t.size, 50)) + [fo.t.size - 1]
    prev = None
    for k in coarse:
        if not _returns(model, sep, fo.x[k, :N]):
            break
        prev = k
    else:
        return ControllingUEP(None, None, None, "the fault-on trajectory never leaves the "
                              "basin of the reduced angle flow (no exit point)")
    if prev is None:
        return ControllingUEP(None, None, 0.0, "the pre-fault state is outside the basin of "
                              "the post-fault reduced angle flow")
    for j in range(prev + 5, k, 5):
        if not _returns(model, sep, fo.x[j, :N]):
            k = j
            break
        prev = j
    # bisection on the fault-on trajectory between the samples prev (inside) and k (outside)
    ta, tb = fo.t[prev], fo.t[k]
    da, db = fo.x[prev, :N], fo.x[k, :N]
    while tb - ta > tol:
        tm = 0.5 * (ta + tb)
        dm = fo.state_at(sim, sc, tm)[:N]
        if _returns(model, sep, dm):
            ta, da = tm, dm
        else:
            tb, db = tm, dm
    starts = []
    for d0 in (db, da):
        D, rn = _flow(model, sep, d0, span)
        if D is not None:
            j = next((i for i in range(1, rn.size - 1)
                      if rn[i] <= rn[i - 1] and rn[i] < rn[i + 1]), int(np.argmin(rn)))
            starts.append(D[:, j])
    starts += [db, da]          # one-dimensional stable manifolds: the exit point itself
    for d0 in starts:
        eq = solve_equilibrium(model, d0, sep.iref, sep.p, sep.net)
        if eq is not None and eq.type >= 1:
            x = np.concatenate([eq.delta, np.zeros(N)])
            return ControllingUEP(eq, E.V(x), float(ta), V_exit=E.V_delta(da))
    return ControllingUEP(None, None, float(ta), "Newton from the minimum gradient point "
                          "found no UEP", V_exit=E.V_delta(da))


# --------------------------------------------------------------------------------------
# certified neighbourhood of the SEP and confirmation by simulation
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LocalCertificate:
    """Ellipsoid {x : (x - x_s)' P (x - x_s) < c} on which the exact derivative of the
    quadratic Lyapunov function is negative: forward invariant, inside the basin."""

    x_s: np.ndarray
    P: np.ndarray
    c: float
    c_found: float                  # level where 2 y'P f first turned >= 0 (before safety)
    rays: int
    info: dict = field(default_factory=dict)

    def contains(self, X: np.ndarray) -> np.ndarray:
        Y = np.atleast_2d(X) - self.x_s
        return np.einsum("ki,ij,kj->k", Y, self.P, Y) < self.c


def local_certificate(model: Model, sep: Equilibrium, *, rays: int | None = None,
                      grid: int = 30, safety: float = 0.5, seed: int = 0) -> LocalCertificate:
    """The largest level c (times ``safety``) with 2 y'P f(x_s + y) < 0 on 0 < y'Py <= c.

    P solves A'P + PA = -W (A = df/dx at the SEP, W scales angles and frequencies alike).
    A first c is found on ``rays`` random directions (default 1,000, or 200 above 50
    inverters: only a start, the NLP below decides; ``grid`` levels each, mapped calls);
    then IPOPT maximises (2 y'P f)/(y'Py) over {0 < y'Py <= c} from the four best samples,
    and every point with a non-negative derivative shrinks c below its level, until the
    maximum found is negative (at most 20 rounds; else c = 0: nothing is certified).
    """
    key = ("local_certificate", sep.x.tobytes(), sep.p.tobytes(), sep.net.tobytes())
    if key in model.memo:
        return model.memo[key]
    N, nx = model.N, model.nx
    rays = rays or (1000 if N <= 50 else 200)
    A = np.asarray(model.jac_x(sep.x, sep.p, sep.iref, sep.net))
    xs = sep.x
    # weight: frequencies move ~1/omega_b of the angles
    w = np.concatenate([np.ones(N), np.full(N, model.omega_b ** 2 * 1e-2)])
    P = solve_continuous_lyapunov(A.T, -np.diag(w))
    P = (P + P.T) / 2
    if np.linalg.eigvalsh(P)[0] <= 0:
        raise NumericalError("the Lyapunov equation at the SEP gave no positive definite P "
                             "(is the SEP stable?)")
    L = np.linalg.cholesky(P)
    rng = np.random.default_rng(seed)
    U = rng.normal(size=(rays, nx))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    Dirs = np.linalg.solve(L.T, U.T).T                    # y'Py = 1 on every direction
    # largest radius: the angle box of +-pi
    rmax = np.pi / np.max(np.abs(Dirs[:, :N]), axis=1)
    s = np.linspace(0, 1, grid + 1)[1:] ** 2              # dense near the SEP
    T = rmax[:, None] * s[None, :]
    Y = (Dirs[:, None, :] * T[:, :, None]).reshape(-1, nx)
    F = model.many(model.f, xs + Y, sep.p, sep.iref, sep.net)[0][:, :, 0]
    dVP = 2 * np.einsum("ki,ij,kj->k", Y, P, F).reshape(rays, grid)
    bad = dVP >= 0
    t_ray = np.where(bad.any(axis=1), T[np.arange(rays), np.argmax(bad, axis=1)], rmax)
    c_rays = float(np.min(t_ray) ** 2)
    # refine: the largest c with max over {0 < q <= c} of (2 y'P f)/q below zero, by IPOPT
    # from the best samples; a point with a non-negative derivative found at level s shrinks
    # c below s, until the maximum is negative
    ratio = (dVP / T ** 2).ravel()
    lev = (T ** 2).ravel()
    U_s = np.repeat(U, grid, axis=0)
    solve = _ratio_nlp(model, sep, P, L)
    Linv_T = np.linalg.inv(L.T)

    def first_bad_level(u, s_hi):
        """Smallest level on the ray through u where the derivative is >= 0 (scan)."""
        lv = np.linspace(0, s_hi, 201)[1:]
        Yr = np.sqrt(lv)[:, None] * (Linv_T @ u)[None, :]
        Fr = model.many(model.f, xs + Yr, sep.p, sep.iref, sep.net)[0][:, :, 0]
        h = 2 * np.einsum("ki,ij,kj->k", Yr, P, Fr)
        k = _first(h >= 0)
        return lv[k] if k is not None else s_hi

    c, worst, rounds = c_rays, -np.inf, 0
    for rounds in range(1, 21):
        inside = np.flatnonzero(lev <= c)
        top = inside[np.argsort(ratio[inside])[-4:]]
        worst, bad_pt = -np.inf, None
        for k in top:
            r, s_k, u_k = solve(U_s[k], min(lev[k], c), c)
            if r is not None and r > worst:
                worst, bad_pt = r, (s_k, u_k)
        if worst < 0 or bad_pt is None:
            break
        c = 0.95 * min(first_bad_level(bad_pt[1] / np.linalg.norm(bad_pt[1]), bad_pt[0]), c)
    else:
        c = 0.0                 # no level certified: confirmations stay undecided
    cert = LocalCertificate(xs.copy(), P, safety * c, c, rays,
                            {"c_rays": c_rays, "max_ratio": worst, "rounds": rounds})
    model.memo[key] = cert
    return cert


def _ratio_nlp(model, sep, P, L):
    """max (2 y'P f(x_s + y)) / (y'Py) over y = t L^-T u, u'u = 1, t in (0, sqrt(c)].

    One NLP per model, parametrised by (x_s, L^-T, L^-1 P, p, iref, net), reused for every
    post-fault network (building it per SEP cost 0.3-0.5 s of each certificate). SX and
    exact Hessians up to EXPAND_MAX_N inverters; MX and IPOPT's limited-memory Hessian
    above (the exact Hessian of 2 y'P f is dense in all 2N states)."""
    nx = model.nx
    if "lyap_ratio_nlp" not in model.memo:
        u = ca.MX.sym("u", nx)
        t = ca.MX.sym("t")
        sz = [nx, nx * nx, nx * nx, model.sym.p.numel(), model.sym.iref.numel(),
              model.sym.net.numel()]
        par = ca.MX.sym("par", sum(sz))
        cut = np.cumsum([0] + sz)
        xs_, W_, Q_, p_, i_, n_ = [par[int(a):int(b)] for a, b in zip(cut[:-1], cut[1:])]
        W, Q = ca.reshape(W_, nx, nx), ca.reshape(Q_, nx, nx)
        f = model.f.call([xs_ + t * ca.mtimes(W, u), p_, i_, n_], True, False)[0]
        h = 2 * ca.mtimes([u.T, Q, f]) / t
        small = model.N <= EXPAND_MAX_N
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": 80, "ipopt.tol": 1e-8, "expand": small,
                "show_eval_warnings": False}
        if not small:
            opts["ipopt.hessian_approximation"] = "limited-memory"
        model.memo["lyap_ratio_nlp"] = ca.nlpsol(
            "lyap_ratio", "ipopt", {"x": ca.vertcat(u, t), "f": -h,
                                    "g": ca.dot(u, u) - 1, "p": par}, opts)
    S = model.memo["lyap_ratio_nlp"]
    W = np.linalg.inv(L.T)
    pval = np.concatenate([sep.x, W.ravel(order="F"), (W.T @ P).ravel(order="F"), sep.p,
                           sep.iref, sep.net])

    def solve(u0, s0, c):
        """(ratio, level, u) at IPOPT's optimum from (u0, s0), or Nones."""
        rc = np.sqrt(c)
        sol = S(x0=np.concatenate([u0, [np.sqrt(s0)]]), p=pval,
                lbx=np.concatenate([-2 * np.ones(nx), [1e-6 * rc]]),
                ubx=np.concatenate([2 * np.ones(nx), [rc]]), lbg=0, ubg=0)
        if S.stats()["return_status"] not in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
            return None, None, None
        z = np.asarray(sol["x"]).ravel()
        return -float(sol["f"]), float(z[-1]) ** 2, z[:-1]

    return solve


@dataclass(frozen=True)
class Confirmation:
    certified: bool | None          # True: reached the certified ellipsoid; False: slipped;
    #                                 None: neither within the horizon
    t: float                        # post-fault time when decided (or the horizon)
    message: str


def confirm(sim: Simulator, sc: Scenario, x0: np.ndarray, cert: LocalCertificate, *,
            horizon: float | None = None, chunk: float = 0.25, points: int = 25
            ) -> Confirmation:
    """Post-fault simulation from ``x0`` until it enters the certified ellipsoid (stable, a
    proof), an angle slips by 2 pi (unstable), or ``horizon`` passes (undecided). The
    default horizon is six time constants of the slowest mode of the post-fault SEP, at
    least 20 s and at most 600 s (lightly damped machines decay slowly: the slowest mode of
    ieee39_mixed has sigma = 0.0106 1/s, so six time constants are 566 s)."""
    if horizon is None:
        sigma = -float(np.max(sc.sep_post.eigenvalues.real))
        horizon = float(np.clip(6.0 / sigma, 20.0, 600.0)) if sigma > 0 else 20.0
    N = sim.model.N
    iref = sc.sep_pre.iref
    x = np.asarray(x0, float)
    if cert.contains(x)[0]:
        return Confirmation(True, 0.0, "x(t_c) lies in the certified neighbourhood of the SEP")
    t0 = 0.0
    while t0 < horizon - 1e-12:
        T = min(chunk, horizon - t0)
        try:
            tt, xx = sim.integrate(x, T, sc.p_post, iref, sc.net_post, points)
        except NumericalError as exc:
            return Confirmation(None, t0, f"post-fault integration failed: {exc}")
        inside = cert.contains(xx)
        if inside.any():
            k = int(np.argmax(inside))
            return Confirmation(True, t0 + tt[k], "the post-fault trajectory reaches the "
                                "certified neighbourhood of the SEP")
        if np.any(np.abs(xx[:, :N] - sc.sep_post.delta) > 2 * np.pi):
            return Confirmation(False, t0 + tt[-1], "an angle slips by 2 pi after clearing")
        x = xx[-1]
        t0 += T
        chunk = min(2 * chunk, 2.0)
    return Confirmation(None, horizon, f"no decision within {horizon:g} s after clearing")


# --------------------------------------------------------------------------------------
# one fault, every t_c: the energy analysis shared by assess, cct, validate
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FaultAnalysis:
    """Energy analysis of one fault: V_cr by ``criterion``, the dense fault-on trajectory and
    its first exit. ``predicted(t_c)`` is the energy verdict for every clearing time."""

    fault: object
    scenario: Scenario
    energy: EnergyFunction
    criterion: str
    V_cr: float | None              # None: uncertified (see messages)
    source: str | None              # which candidate V_cr is: "cuep", "uep" or "boundary"
    critical: CriticalEnergy | None  # the fault-independent candidates (None: not needed,
    #                                  the controlling UEP was found)
    cuep: ControllingUEP | None
    fault_on: FaultOn
    exit: Exit | None
    messages: tuple[str, ...] = ()

    @property
    def certified(self) -> bool:
        return self.V_cr is not None

    @property
    def cct_energy(self) -> float | None:
        """The energy CCT t_exit; None when uncertified or when no exit was found."""
        return self.exit.t if self.exit is not None else None

    def predicted(self, t_clear: float) -> str:
        if not self.certified:
            return "uncertified"
        if self.exit.t is None:
            return "stable" if t_clear <= self.exit.t_end else "uncertified"
        return "stable" if t_clear < self.exit.t else "unstable"

    def V_max(self, t_clear: float) -> float:
        """max V(x_f(t)) over the samples of [0, t_c]."""
        return float(np.max(self.fault_on.V[self.fault_on.t <= t_clear + 1e-12]))


def analyse_fault(sim: Simulator, sc: Scenario, E: EnergyFunction,
                  criterion: str = DEFAULT_CRITERION, *, t_max: float = 2.0,
                  critical: CriticalEnergy | None = None) -> FaultAnalysis:
    """V_cr by ``criterion`` ("cuep": the fault's controlling UEP, "pebs": the potential
    energy at the fault-on trajectory's exit point, both falling back to the closest UEP with
    a message; "uep": the closest UEP inside Omega; "min": eq. (39) literally), and
    the first exit of the fault-on trajectory (up to ``t_max``) from the certified estimate."""
    if criterion not in CRITERIA:
        from .errors import ParameterError
        raise ParameterError(f"unknown criterion {criterion!r}; use one of {CRITERIA}")
    model = sim.model
    msgs: list[str] = []

    def fixed():
        """The fault-independent candidates (dOmega only where it is used)."""
        return critical or critical_energy(model, sc.sep_post,
                                           "min" if criterion == "min" else "uep", energy=E,
                                           boundary=None)

    ce = cu = None
    if criterion in ("cuep", "pebs"):
        fo = fault_on(sim, sc, E, t_max)
        cu = controlling_uep(sim, sc, E, fo)
        v = cu.V if criterion == "cuep" else cu.V_exit
        if v is not None and v > 0:
            V_cr, source = v, criterion
            ce = critical
        else:
            ce = fixed()
            msgs += list(ce.messages)
            what = "controlling UEP" if criterion == "cuep" else "exit point"
            msgs.append(f"no {what} ({cu.message or 'V <= 0 there'}): V_cr falls back to "
                        f"the closest-UEP candidate")
            V_cr, source = ce.value, "uep" if ce.V_uep is not None else "boundary"
    else:
        ce = fixed()
        msgs += list(ce.messages)
        fo = fault_on(sim, sc, E, t_max, stop_V=ce.value)
        V_cr, source = ce.value, ce.active if criterion == "min" else (
            "uep" if ce.V_uep is not None else "boundary")
    if model.n and E.lambda_min(sc.sep_post.delta) <= 0:
        if not any("outside Omega" in m for m in msgs):
            msgs.append("the SEP lies outside Omega (lambda_min(M(delta^s)) <= 0): no "
                        "certificate")
        V_cr = None
    if V_cr is not None and V_cr <= 0:
        msgs.append(f"V_cr = {V_cr:.4g} <= 0 certifies nothing: uncertified")
        V_cr = None
    if V_cr is None:
        source = None
        if not any("uncertified" in m or "no certificate" in m for m in msgs):
            msgs.append("no positive V_cr: uncertified")
    ex = first_exit(fo, V_cr) if V_cr is not None else None
    if ex is not None and ex.reason == "none":
        msgs.append(ex.message)
    return FaultAnalysis(sc.fault, sc, E, criterion, V_cr, source, ce, cu, fo, ex, tuple(msgs))


__all__ = ["FaultAnalysis", "analyse_fault", "CRITERIA", "DEFAULT_CRITERION", "FaultOn",
           "fault_on", "Exit", "first_exit", "ControllingUEP", "controlling_uep",
           "LocalCertificate", "local_certificate", "Confirmation", "confirm", "wrap"]
