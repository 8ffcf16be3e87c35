"""AC power flow (Newton-Raphson, polar form) on the full Y-bus: the operating point that
initialises machines and, where a case asks for it, loads and inverter set-points.

Bus types: the slack (|V|, angle 0), PV buses (P and |V| given: machines, grid-forming
inverters), PQ buses (P, Q given: loads, grid-following inverters). Loads are constant
power during the solve. Sparse Jacobian and LU (SciPy), as in MATPOWER's newtonpf: the
bundled ACTIVSg2000 case has 2,000 buses.
"""

from __future__ import annotations

from dataclasses import dataclass

import warnings

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ConvergenceError


@dataclass(frozen=True)
class PowerFlow:
    V: np.ndarray            # complex bus voltages, in the order of the Y-bus
    S: np.ndarray            # complex power injected at every bus (p.u.)
    iterations: int
    mismatch: float


def solve_power_flow(Y: np.ndarray, slack: int, pv: np.ndarray, P: np.ndarray, Q: np.ndarray,
                     Vm: np.ndarray, *, tol: float = 1e-10, max_iter: int = 30,
                     name: str = "", Va0: np.ndarray | None = None,
                     buses: np.ndarray | None = None) -> PowerFlow:
    """Newton-Raphson power flow.

    ``Y`` complex (nb x nb, dense or scipy.sparse), ``slack`` index, ``pv`` indices; ``P``, ``Q`` the specified
    injections (p.u., Q ignored at PV and slack buses), ``Vm`` the magnitudes at PV and slack
    buses (ignored at PQ buses, where it is the start value). ``buses`` (the bus numbers)
    name buses in the error. Where Newton fails, a continuation in the load and dispatch
    (all injections scaled by lambda) says how much of them the network can carry.
    """
    Y = sp.csr_matrix(Y)
    pv = np.asarray(pv, dtype=int)
    Ssp = np.asarray(P, float) + 1j * np.asarray(Q, float)
    Va = None if Va0 is None else np.asarray(Va0, float)
    pf, mis = _newton(Y, slack, pv, Ssp, np.asarray(Vm, float), Va, tol, max_iter)
    if pf is not None:
        return pf
    num = (lambda k: int(buses[k])) if buses is not None else (lambda k: k)
    big = int(np.argmax(np.abs(Ssp)))
    if not np.isfinite(mis) or np.abs(Ssp[big]) > 1e6:
        raise ConvergenceError(f"{name}: the AC power flow overflowed: an injection of "
                               f"{np.abs(Ssp[big]):.3g} p.u. at bus {num(big)} is out of range; "
                               f"check the loads and dispatch", residual=mis,
                               iterations=max_iter)
    lam, V = _loadability(Y, slack, pv, Ssp, np.asarray(Vm, float), tol)
    why = ""
    if lam is not None:
        low = int(np.argmin(np.abs(V)))
        why = (f": a continuation from no load solves only up to {lam:.0%} of this load and "
               f"dispatch (lowest |V| there {np.abs(V[low]):.2f} p.u., bus {num(low)}), so "
               f"with constant-power loads there is likely no operating point; reduce the "
               f"loads or add generation")
    raise ConvergenceError(f"{name}: the AC power flow did not converge (mismatch {mis:.3g} "
                           f"p.u. after {max_iter} iterations)"
                           + (why or ": check the dispatch and loads"),
                           residual=mis, iterations=max_iter)


def _newton(Y, slack, pv, Ssp, Vm, Va0, tol, max_iter):
    """(PowerFlow, mismatch) where Newton converges, else (None, last mismatch); numpy's
    overflow on a diverging run is the failure, not a warning."""
    nb = Y.shape[0]
    pq = np.setdiff1d(np.arange(nb), np.append(pv, slack)).astype(int)
    pvpq = np.concatenate([pv, pq])
    Vm = Vm.copy()
    Va = np.zeros(nb) if Va0 is None else Va0.copy()
    V = Vm * np.exp(1j * Va)
    mis = np.inf
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("error", spla.MatrixRankWarning)
        for it in range(1, max_iter + 1):
            I = Y @ V
            S = V * np.conj(I)
            dS = S - Ssp
            F = np.concatenate([dS.real[pvpq], dS.imag[pq]])
            mis = float(np.max(np.abs(F))) if F.size else 0.0
            if mis < tol:
                return PowerFlow(V, S, it - 1, mis), mis
            if not np.isfinite(mis):
                break
            # dS/dVa and dS/dVm (MATPOWER's dSbus_dV), sparse: ACTIVSg2000 has 2,000 buses
            diagV, diagI = sp.diags(V), sp.diags(I)
            diagVn = sp.diags(V / np.abs(V))
            dS_dVa = (1j * diagV @ (diagI - Y @ diagV).conj()).tocsr()
            dS_dVm = (diagV @ (Y @ diagVn).conj() + diagI.conj() @ diagVn).tocsr()
            J = sp.bmat([[dS_dVa.real[pvpq][:, pvpq], dS_dVm.real[pvpq][:, pq]],
                         [dS_dVa.imag[pq][:, pvpq], dS_dVm.imag[pq][:, pq]]], format="csc")
            try:
                dx = spla.spsolve(J, -F)
            except spla.MatrixRankWarning:
                break
            if not np.all(np.isfinite(dx)):
                break
            Va[pvpq] += dx[:pvpq.size]
            Vm[pq] += dx[pvpq.size:]
            V = Vm * np.exp(1j * Va)
    return None, mis


def _loadability(Y, slack, pv, Ssp, Vm, tol, steps: int = 10, halvings: int = 6):
    """(lambda, V) of the largest fraction of the injections ``Ssp`` found solvable by a
    continuation from no load (warm-started Newton, then bisection); None if not even a
    tenth of them is, or if all of them are (then the start was the trouble)."""
    good, bad, V = 0.0, None, None
    start = (Vm.copy(), None)
    for lam in np.linspace(1.0 / steps, 1.0, steps):
        pf, _ = _newton(Y, slack, pv, lam * Ssp, *start, tol, 20)
        if pf is None:
            bad = lam
            break
        good, V = lam, pf.V
        start = (_magnitudes(pf.V, Vm, pv, slack), np.angle(pf.V))
    if bad is None or V is None:
        return None, None
    for _ in range(halvings):
        mid = (good + bad) / 2
        pf, _ = _newton(Y, slack, pv, mid * Ssp, *start, tol, 20)
        if pf is None:
            bad = mid
        else:
            good, V = mid, pf.V
            start = (_magnitudes(pf.V, Vm, pv, slack), np.angle(pf.V))
    return good, V


def _magnitudes(V, Vm, pv, slack):
    """Start magnitudes from a solution ``V``, the set-points kept at PV and slack buses."""
    out = np.abs(V)
    out[pv] = Vm[pv]
    out[slack] = Vm[slack]
    return out
