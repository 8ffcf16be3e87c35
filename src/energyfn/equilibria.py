"""Equilibria: the pre-fault SEP (with the GFL current fixed point) and, later, UEPs.

All Newton solves use the model's exact CasADi Jacobians.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .errors import ConvergenceError, NumericalError, UnstableEquilibriumError
from .model import Model


@dataclass(frozen=True)
class Equilibrium:
    """An equilibrium of the model: angles, zero frequencies, and its small-signal data."""

    x: np.ndarray                 # full state (omegas are zero)
    iref: np.ndarray              # GFL current references [I_d, I_q] it was computed with
    p: np.ndarray                 # parameter vector it was computed with
    net: np.ndarray               # network vector it was computed with
    state_names: tuple[str, ...]
    residual: float               # inf-norm of f at x
    iterations: int
    eigenvalues: np.ndarray       # of df/dx at x
    type: int                     # number of eigenvalues with positive real part

    @property
    def delta(self) -> np.ndarray:
        return self.x[: self.x.size // 2]

    @property
    def stable(self) -> bool:
        return bool(np.max(self.eigenvalues.real) < 0)

    @property
    def damping_ratios(self) -> np.ndarray:
        lam = self.eigenvalues
        mag = np.abs(lam)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(mag > 0, -lam.real / mag, 1.0)

    @property
    def states(self) -> dict[str, float]:
        return {k: float(v) for k, v in zip(self.state_names, self.x)}

    @property
    def currents(self) -> dict[str, float]:
        n = self.iref.size // 2
        out = {}
        for i in range(n):
            out[f"I_L{i + 1}_d"] = float(self.iref[i])
            out[f"I_L{i + 1}_q"] = float(self.iref[n + i])
        return out


def newton(fun: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], z0: np.ndarray, *,
           tol: float = 1e-12, max_iter: int = 50) -> tuple[np.ndarray, float, int, bool]:
    """Damped Newton with backtracking on ||r||_2. Returns (z, ||r||_inf, iterations, ok)."""
    z = np.array(z0, dtype=float)
    r, J = fun(z)
    nr = np.linalg.norm(r)
    it = 0
    for it in range(1, max_iter + 1):
        if not np.all(np.isfinite(r)) or not np.all(np.isfinite(J)):
            return z, float("nan"), it, False
        if np.max(np.abs(r)) < tol:
            return z, float(np.max(np.abs(r))), it - 1, True
        try:
            dz = np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            dz = np.linalg.lstsq(J, -r, rcond=None)[0]
        t = 1.0
        while True:
            zn = z + t * dz
            rn, Jn = fun(zn)
            nn = np.linalg.norm(rn)
            if np.isfinite(nn) and (nn < (1 - 1e-4 * t) * nr or t < 1e-4):
                break
            t *= 0.5
        z, r, J, nr = zn, rn, Jn, nn
    ok = bool(np.all(np.isfinite(r)) and np.max(np.abs(r)) < tol)
    return z, float(np.max(np.abs(r))), it, ok


def _analyse(model: Model, x, iref, p, net, residual, iters) -> Equilibrium:
    A = np.asarray(model.jac_x(x, p, iref, net))
    if not np.all(np.isfinite(A)):
        raise NumericalError("the Jacobian at the equilibrium contains NaN/Inf")
    lam = np.linalg.eigvals(A)
    typ = int(np.sum(lam.real > 1e-9))
    return Equilibrium(x=x, iref=iref, p=p, net=net, state_names=model.state_names,
                       residual=residual, iterations=iters, eigenvalues=lam, type=typ)


def find_sep(model: Model, p: np.ndarray | None = None, net: np.ndarray | None = None, *,
             x0: np.ndarray | None = None, tol: float = 1e-12, max_iter: int = 50,
             require_stable: bool = True) -> Equilibrium:
    """Pre-fault SEP by Newton on [u_q = 0, P_M = P_ref, I_d|u_L| = P, I_q|u_L| = -Q].

    Raises :class:`ConvergenceError` if Newton fails and :class:`UnstableEquilibriumError`
    if the equilibrium found is not small-signal stable (unless ``require_stable=False``).
    """
    p = model.p0 if p is None else np.asarray(p, dtype=float)
    net = model.net0 if net is None else np.asarray(net, dtype=float)
    n, N = model.n, model.N
    pl = p[0:n]
    ql = p[n:2 * n]
    z0 = np.concatenate([np.zeros(N) if x0 is None else np.asarray(x0)[:N], pl, -ql])

    def fun(z):
        r, J = model.sep_residual(z, p, net)
        return np.asarray(r).ravel(), np.asarray(J)

    z, res, it, ok = newton(fun, z0, tol=tol, max_iter=max_iter)
    if not ok:
        raise ConvergenceError(
            f"SEP Newton did not converge for case '{model.case.name}' "
            f"(variant '{model.case.variant_name}') after {it} iterations: residual "
            f"{res:.3g}. Hint: the operating point may not exist for these set-points "
            f"(loading too high, U_g too low); try smaller P/Q references or a start x0.",
            residual=res, iterations=it)
    x = np.concatenate([z[:N], np.zeros(N)])
    iref = z[N:]
    eq = _analyse(model, x, iref, p, net, res, it)
    if require_stable and not eq.stable:
        worst = eq.eigenvalues[np.argmax(eq.eigenvalues.real)]
        raise UnstableEquilibriumError(
            f"the equilibrium found for case '{model.case.name}' (variant "
            f"'{model.case.variant_name}') is not small-signal stable: eigenvalue "
            f"{worst.real:.4g}{worst.imag:+.4g}j has positive real part "
            f"({eq.type} unstable modes)", equilibrium=eq)
    return eq


def solve_equilibrium(model: Model, delta0: np.ndarray, iref: np.ndarray,
                      p: np.ndarray | None = None, net: np.ndarray | None = None, *,
                      tol: float = 1e-11, max_iter: int = 40) -> Equilibrium | None:
    """Newton on f(delta, 0) = 0 with fixed GFL currents; None if it does not converge."""
    p = model.p0 if p is None else p
    net = model.net0 if net is None else net
    N = model.N

    def fun(d):
        x = np.concatenate([d, np.zeros(N)])
        fx = np.asarray(model.f(x, p, iref, net)).ravel()[N:]
        J = np.asarray(model.jac_x(x, p, iref, net))[N:, :N]
        return fx, J

    d, res, it, ok = newton(fun, delta0, tol=tol, max_iter=max_iter)
    if not ok:
        return None
    x = np.concatenate([d, np.zeros(N)])
    return _analyse(model, x, iref, p, net, res, it)
