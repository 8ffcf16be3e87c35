"""The outcome of a run, read off its samples (docs/method.md, Simulation): a slip, a return
to the post-fault SEP, another equilibrium, a sustained oscillation; and the slip, settle and
decay tests that also stop a run early.
"""

from __future__ import annotations

import numpy as np

from ..analysis.equilibria import Equilibrium
from ..model.model import Model
from .options import Outcome, RunStatus, SimOptions


def has_slipped(xx, sep, N, o) -> bool:
    """Some sample's angle is off the SEP's by more than the slip angle (``o.slip_angle``)."""
    return bool(np.any(np.abs(xx[:, :N] - sep.delta) > o.slip_angle))


def is_decaying(t, X, N, t_clear, w_s, ratio: float = 0.98) -> bool:
    """The peak |omega - omega_s| of the last fifth of the post-fault run is below ``ratio``
    times the peak of the fifth before it (a slow but real decay, not a sustained
    oscillation); omega_s: the SEP's frequencies (0 with an infinite bus; docs/method.md C19)."""
    post = t >= t_clear
    t, X = t[post], X[post]
    T = t[-1] - t[0]
    w = np.abs(X[:, N:] - w_s).max(axis=1)
    last = t >= t[-1] - 0.2 * T
    prev = (t >= t[-1] - 0.4 * T) & ~last
    return bool(np.any(prev) and w[last].max() < ratio * w[prev].max())


def has_settled(xx, sep, N, o) -> bool:
    """Every sample of a chunk within settle tolerances of the SEP."""
    return bool(np.max(np.abs(xx[:, N:] - sep.x[N:])) < o.settle_tol
                and np.max(np.abs(xx[:, :N] - sep.delta)) < o.settle_angle)


def classify(model: Model, sep: Equilibrium, t, X, status, slipped_early, o: SimOptions) -> Outcome:
    """Outcome of a run (docs/method.md, Simulation): slip, return to the SEP, another equilibrium, or none."""
    if status != RunStatus.success:
        return Outcome.integration_failed
    N = model.N
    if slipped_early:
        return Outcome.pole_slip
    dev = X[:, :N] - sep.delta
    slipped = bool(np.any(np.abs(dev) > o.slip_angle))
    if sep.marginal and not slipped:
        return Outcome.no_slip_undamped
    w_end = np.abs(X[t >= t[-1] - 0.2 * (t[-1] - t[0]), N:] - sep.x[N:]).max()
    settled = w_end < o.settle_tol
    decaying = is_decaying(t, X, N, t[0], sep.x[N:])
    if settled or decaying:
        # converging: to the SEP itself, or to another equilibrium (e.g. a 2 pi shifted copy)
        if np.all(np.abs(dev[-1]) < 0.5):
            return Outcome.returned_to_sep
        return Outcome.other_equilibrium
    return Outcome.pole_slip if slipped else Outcome.sustained_oscillation
