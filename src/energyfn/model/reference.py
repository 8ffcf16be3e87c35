"""A plain NumPy right-hand side of the reduced ODE (20), independent of CasADi.

Used as the scipy baseline in benchmarks and as a cross-check in tests (test_model.py). Same conventions
as :mod:`energyfn.model`.
"""

from __future__ import annotations

import numpy as np

from ..network.reduction import ReducedNetwork


def numpy_rhs(rn: ReducedNetwork, p: np.ndarray, iref: np.ndarray, omega_b: float):
    """Return ``f(t, x)`` for scipy's ``solve_ivp``."""
    n, m = rn.n, rn.m
    N = n + m
    P_L, Q_L, KP, KI = (p[k * n:(k + 1) * n] for k in range(4))
    o = 4 * n
    P_M, U, J, D = (p[o + k * m:o + (k + 1) * m] for k in range(4))
    Ug = p[-1]
    I = iref[:n] + 1j * iref[n:]
    Z, KLM, KLg, KML, YM, YMg = rn.Z, rn.K_LM, rn.K_Lg, rn.K_ML, rn.Y_Mt, rn.Y_Mgt

    def f(t, x):
        dL, dM, wL, wM = x[:n], x[n:N], x[N:N + n], x[N + n:]
        a = np.exp(1j * dL)
        c = np.exp(1j * dM)
        iL = I * a
        uM = U * c
        uL = Z @ iL - KLM @ uM - KLg * Ug
        u_q = (np.conj(a) * uL).imag
        u_d = (np.conj(a) * uL).real
        duL = Z @ (1j * omega_b * wL * iL) - KLM @ (1j * omega_b * wM * uM)
        du_q = -omega_b * wL * u_d + (np.conj(a) * duL).imag
        iM = KML @ iL + YM @ uM + YMg * Ug
        P = U * (np.conj(c) * iM).real
        return np.concatenate([omega_b * wL, omega_b * wM, KI * u_q + KP * du_q,
                               (P_M - P - D * wM) / J])

    return f
