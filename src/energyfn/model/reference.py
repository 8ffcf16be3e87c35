"""A plain NumPy right-hand side of the reduced ODE (20), independent of CasADi.

Used as the scipy baseline in benchmarks and as a cross-check in tests (test_model.py). Same conventions
as :mod:`energyfn.model`.
"""

from __future__ import annotations

import numpy as np

from ..network.reduction import ReducedNetwork
from .layout import Layout


def numpy_rhs(rn: ReducedNetwork, p: np.ndarray, iref: np.ndarray, omega_b: float,
              layout: Layout | None = None):
    """Return ``f(t, x)`` for scipy's ``solve_ivp`` (the unlimited equations; ``layout``
    the model's, default that of a model with no limiters)."""
    n, m = rn.n, rn.m
    L = Layout.build(n, m) if layout is None else layout
    P_L, Q_L, KP, KI, P_M, U, J, D = (p[L.param(k)] for k in ("P_L", "Q_L", "KP", "KI",
                                                              "P_M", "U_M", "J", "D"))
    Ug = p[L.param("U_g")][0]
    I = iref[L.iref("I_d")] + 1j * iref[L.iref("I_q")]
    sl = [L.state(k) for k in ("delta_L", "delta_M", "omega_L", "omega_M")]
    Z, KLM, KLg, KML, YM, YMg = rn.Z, rn.K_LM, rn.K_Lg, rn.K_ML, rn.Y_Mt, rn.Y_Mgt

    def f(t, x):
        dL, dM, wL, wM = (x[k] for k in sl)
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
