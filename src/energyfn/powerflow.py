"""AC power flow (Newton-Raphson, polar form) on the full Y-bus: the operating point that
initialises machines and, where a case asks for it, loads and inverter set-points.

Bus types: the slack (|V|, angle 0), PV buses (P and |V| given: machines, grid-forming
inverters), PQ buses (P, Q given: loads, grid-following inverters). Loads are constant
power during the solve. Pure NumPy, dense Jacobian (the bundled cases have at most a few
hundred buses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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

    ``Y`` dense complex (nb x nb), ``slack`` index, ``pv`` indices; ``P``, ``Q`` the specified
    injections (p.u., Q ignored at PV and slack buses), ``Vm`` the magnitudes at PV and slack
    buses (ignored at PQ buses, where it is the start value).
    """
    nb = Y.shape[0]
    pv = np.asarray(pv, dtype=int)
    pq = np.array([k for k in range(nb) if k != slack and k not in set(pv.tolist())], dtype=int)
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
        # dS/dVa and dS/dVm (MATPOWER's dSbus_dV, dense)
        diagV, diagI = np.diag(V), np.diag(I)
        diagVn = np.diag(V / np.abs(V))
        dS_dVa = 1j * diagV @ np.conj(diagI - Y @ diagV)
        dS_dVm = diagV @ np.conj(Y @ diagVn) + np.conj(diagI) @ diagVn
        J = np.block([[dS_dVa.real[np.ix_(pvpq, pvpq)], dS_dVm.real[np.ix_(pvpq, pq)]],
                      [dS_dVa.imag[np.ix_(pq, pvpq)], dS_dVm.imag[np.ix_(pq, pq)]]])
        try:
            dx = np.linalg.solve(J, -F)
        except np.linalg.LinAlgError:
            break
        Va[pvpq] += dx[:pvpq.size]
        Vm[pq] += dx[pvpq.size:]
        V = Vm * np.exp(1j * Va)
    raise ConvergenceError(f"{name}: the AC power flow did not converge (mismatch {mis:.3g} "
                           f"p.u. after {max_iter} iterations): check the dispatch and loads",
                           residual=mis, iterations=max_iter)
