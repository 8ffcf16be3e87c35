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

from .errors import ConvergenceError


@dataclass(frozen=True)
class PowerFlow:
    V: np.ndarray            # complex bus voltages, in the order of the Y-bus
    S: np.ndarray            # complex power injected at every bus (p.u.)
    iterations: int
    mismatch: float


def solve_power_flow(Y: np.ndarray, slack: int, pv: np.ndarray, P: np.ndarray, Q: np.ndarray,
                     Vm: np.ndarray, *, tol: float = 1e-10, max_iter: int = 30,
                     name: str = "", Va0: np.ndarray | None = None) -> PowerFlow:
    """Newton-Raphson power flow.

    ``Y`` complex (nb x nb, dense or scipy.sparse), ``slack`` index, ``pv`` indices; ``P``, ``Q`` the specified
    injections (p.u., Q ignored at PV and slack buses), ``Vm`` the magnitudes at PV and slack
    buses (ignored at PQ buses, where it is the start value).
    """
    nb = Y.shape[0]
    Y = sp.csr_matrix(Y)
    pv = np.asarray(pv, dtype=int)
    pq = np.setdiff1d(np.arange(nb), np.append(pv, slack)).astype(int)
    pvpq = np.concatenate([pv, pq])
    Vm = np.asarray(Vm, float).copy()
    Va = np.zeros(nb) if Va0 is None else np.asarray(Va0, float).copy()
    V = Vm * np.exp(1j * Va)
    Ssp = P + 1j * Q
    mis = np.inf
    for it in range(1, max_iter + 1):
        I = Y @ V
        S = V * np.conj(I)
        dS = S - Ssp
        F = np.concatenate([dS.real[pvpq], dS.imag[pq]])
        mis = float(np.max(np.abs(F))) if F.size else 0.0
        if mis < tol:
            return PowerFlow(V, S, it - 1, mis)
        # dS/dVa and dS/dVm (MATPOWER's dSbus_dV), sparse: ACTIVSg2000 has 2,000 buses
        diagV, diagI = sp.diags(V), sp.diags(I)
        diagVn = sp.diags(V / np.abs(V))
        dS_dVa = (1j * diagV @ (diagI - Y @ diagV).conj()).tocsr()
        dS_dVm = (diagV @ (Y @ diagVn).conj() + diagI.conj() @ diagVn).tocsr()
        J = sp.bmat([[dS_dVa.real[pvpq][:, pvpq], dS_dVm.real[pvpq][:, pq]],
                     [dS_dVa.imag[pq][:, pvpq], dS_dVm.imag[pq][:, pq]]], format="csc")
        with warnings.catch_warnings():
            warnings.simplefilter("error", spla.MatrixRankWarning)
            try:
                dx = spla.spsolve(J, -F)
            except spla.MatrixRankWarning:
                break
        if not np.all(np.isfinite(dx)):
            break
        Va[pvpq] += dx[:pvpq.size]
        Vm[pq] += dx[pvpq.size:]
        V = Vm * np.exp(1j * Va)
    raise ConvergenceError(f"{name}: the AC power flow did not converge (mismatch {mis:.3g} "
                           f"p.u. after {max_iter} iterations): check the dispatch and loads",
                           residual=mis, iterations=max_iter)
