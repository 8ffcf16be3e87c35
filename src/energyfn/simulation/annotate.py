"""The energy along a trajectory: V, the Omega margin lambda_min(M) and r_max at every
sample (the fault-on trajectory's first exit, C10, and a run's ``with_energy``). The one
module of simulation/ that asks analysis.energy.
"""

from __future__ import annotations

import numpy as np

from ..analysis.energy import EnergyFunction, energy_function
from ..analysis.equilibria import Equilibrium
from ..model.model import Model


def energy_along(E: EnergyFunction, X: np.ndarray, with_rmax: bool = True):
    """V, lambda_min(M) and r_max (None unless ``with_rmax``) at every row of X, evaluated by
    mapped calls (Model.many)."""
    K = X.shape[0]
    b = E.bound
    m = E.model
    V = m.many(E.fns.V, X, *b)[0][:, 0, 0]
    if m.n == 0:
        return V, np.full(K, np.inf), np.zeros(K)
    if with_rmax:
        Ms, Gs = m.many(E.fns.omega, X, *b)[:2]
    else:
        # M(delta) alone (the fault-on trajectory: 0.6 against 1.5 ms per 200 points on
        # ieee14_mixed, the same matrices)
        Ms = m.many(E.fns.M_delta, X[:, :m.N], *b)[0]
    # a non-finite M has no eigenvalues: NaN there (LAPACK may answer 0 for a NaN matrix)
    ok = np.isfinite(Ms).all(axis=(1, 2))
    Ms = np.where(ok[:, None, None], Ms, 0.0)
    lam = np.where(ok, np.linalg.eigvalsh((Ms + Ms.transpose(0, 2, 1)) / 2)[:, 0], np.nan)
    if not with_rmax:
        return V, lam, None
    Gs = Gs[:, :, 0].T
    gn = np.linalg.norm(Gs, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rmax = np.where(lam > 0, 2 * gn / lam, np.inf)
    rmax = np.where(gn == 0, 0.0, rmax)
    return V, lam, rmax


def annotate(m: Model, sep_post: Equilibrium, X: np.ndarray, energy: EnergyFunction | None):
    """(V, lambda_min(M), r_max, |omega_L|) along the states X of a run that ended at the
    stable post-fault SEP ``sep_post``: V of ``energy``, or of the default energy function
    there (the tef without an infinite bus, C23)."""
    E = energy or energy_function(m, sep_post)
    V, lam, rmax = energy_along(E, X)
    wn = np.linalg.norm(X[:, m.sl_wL], axis=1) if m.n else np.zeros(X.shape[0])
    return V, lam, rmax, wn


def energy_for(m: Model, sep_post: Equilibrium, kind: str | None) -> EnergyFunction:
    """The energy function ``kind`` (C18; None: the default) at the post-fault SEP, for
    :func:`annotate`."""
    return energy_function(m, sep_post, kind=kind)
