"""A certified neighbourhood of the post-fault SEP that turns a post-fault simulation into a
proof (docs/method.md C11), and the confirmation that runs that simulation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from .equilibria import Equilibrium
from .errors import NumericalError
from .faulton import _first
from .model import Model
from .simulate import EXPAND_MAX_N, Scenario, Simulator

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


__all__ = ["LocalCertificate", "local_certificate", "Confirmation", "confirm"]
