"""The centre of inertia (docs/method.md C19, C23), the one home of its rule.

With no infinite bus the angles are taken in the frame of the centre of inertia of the GFM
inverters and machines: weights J / sum(J), 0 on the GFL inverters (no inertia). The frame
turns at omega_COI = sum(J omega_M) / sum(J); the angles stay on the hyperplane c'delta = 0,
which is parametrised by every state but the angle of the largest J.

Each function takes the inertias J (and D) themselves, not the parameter vector: the layout
says where they sit, this module what they mean. CasADi and NumPy forms of one rule sit side
by side, each written as its callers evaluated it before (the same rounding).
"""

from __future__ import annotations

import casadi as ca
import numpy as np


# --- CasADi: inside the model, the energy functions and the integrators ----------------
def frequency(J, w):
    """omega_COI = sum(J w) / sum(J): the frame frequency of the GFM and machine speeds w."""
    return ca.dot(J, w) / ca.sum1(J)


def equilibrium_weights(J, D):
    """k with the power left over at an equilibrium, per GFM or machine, k w: D (a common
    frequency w, when some D > 0) or, with every D = 0, J (a common acceleration: a relative
    equilibrium, angles fixed in the frame while its frequency drifts)."""
    return ca.if_else(ca.sum1(D) > 0, D, J)


def weights_all(J, n: int):
    """c (N x 1) with c'x the centre of inertia of the angles (or speeds) x of all N
    devices: 0 for the n GFL, J / sum(J) for the GFM and machines."""
    return ca.vertcat(ca.DM.zeros(n, 1), J / ca.sum1(J))


def relative(a, c):
    """a - (c'a) 1: every entry less its centre of inertia (Pi a, Pi = I - 1 c')."""
    return a - ca.dot(c, a)


def project(x, c, N: int):
    """Pi x for both halves of the state [angles; speeds] (c'1 = 1, Pi^2 = Pi)."""
    return ca.vertcat(relative(x[:N], c), relative(x[N:], c))


# --- NumPy: certificates, canonical copies, the rebuilt f ------------------------------
def angle_weights(J: np.ndarray, n: int) -> np.ndarray:
    """c (N,) as :func:`weights_all`: 0 on the n GFL, J / sum(J) on the GFM and machines."""
    return np.concatenate([np.zeros(n), J / J.sum()])


def centre(J: np.ndarray, x: np.ndarray) -> float:
    """sum(J x) / sum(J) of the GFM and machine angles or speeds x."""
    return float(J @ x / J.sum())


def plane_basis(c: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, S) of the hyperplane c'x = 0 in R^len(c): T (nx x nx-1) has it as its range,
    parametrised by every coordinate but the reference k (c[k] != 0, the largest J), which
    follows from the others; S (nx-1 x nx) drops the reference (S T = I)."""
    nx = c.size
    keep = np.array([i for i in range(nx) if i != k])
    T = np.eye(nx)[:, keep]
    T[k, :] = -c[keep] / c[k]
    return T, np.eye(nx)[keep]
