"""A finished run: the Trajectory, its outcome and message (with the energy along it when
asked), and the post-fault loop both formulations run (chunks until a slip, settling, or
the horizon, extended while still decaying).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field

import numpy as np

from ..tolerances import REACHED_TIME
from ..analysis.equilibria import Equilibrium
from ..errors import NumericalError
from ..data.faults import Fault
from ..model.limits import limiter_record
from ..model.model import Model
from .annotate import annotate
from .classify import classify, has_settled, has_slipped, is_decaying
from .options import Outcome, RunStatus, SimOptions, chunks
from .scenario import Scenario, post_sep_words


@dataclass(frozen=True)
class Trajectory:
    t: np.ndarray
    x: np.ndarray                     # (len(t), nx)
    state_names: tuple[str, ...]
    t_clear: float
    fault: Fault
    outcome: Outcome
    status: RunStatus
    message: str
    formulation: str
    V: np.ndarray | None = None       # energy along the trajectory (post-fault V)
    lambda_min: np.ndarray | None = None   # Omega margin lambda_min(M(delta(t)))
    r_max: np.ndarray | None = None
    omega_L_norm: np.ndarray | None = None
    i_clear: int = 0                  # index of the first post-fault sample (t = t_c)
    extra: dict = field(default_factory=dict)

    def state(self, name: str) -> np.ndarray:
        return self.x[:, self.state_names.index(name)]

    @property
    def x_clear(self) -> np.ndarray:
        return self.x[self.i_clear]

    @property
    def reached_clear(self) -> bool:
        """False when the run ended (slipped) before t_c."""
        return bool(self.t[self.i_clear] >= self.t_clear - REACHED_TIME)

    @property
    def V_clear(self) -> float | None:
        """V at t_c; None without energy, or when the run ended (slipped) before t_c."""
        if self.V is None or not self.reached_clear:
            return None
        return float(self.V[self.i_clear])

    def to_csv(self, path) -> None:
        cols = ["t", *self.state_names]
        data = [self.t, *self.x.T]
        for name, arr in (("V", self.V), ("lambda_min", self.lambda_min), ("r_max", self.r_max),
                          ("omega_L_norm", self.omega_L_norm)):
            if arr is not None:
                cols.append(name)
                data.append(arr)
        from ..outputs import write_atomic

        def write(fh):
            w = csv.writer(fh)
            w.writerow(cols)
            for row in zip(*data):
                w.writerow([f"{v:.12g}" for v in row])

        write_atomic(path, write)


def post_fault_loop(step, ts: list, xs: list, t_clear: float, t_end: float, o: SimOptions,
                    sep: Equilibrium, N: int) -> tuple[bool, bool]:
    """Post-fault chunks from t_c to t_end (appending to ts, xs), stopping early on a slip or
    once settled; a run still decaying at t_end goes on up to o.extend * t_end (slow modes,
    small damping). ``step(T)`` integrates one chunk of length T. Returns (slipped, settled)."""
    t0 = t_clear

    def advance(T):
        """One chunk; True once the run has slipped or settled."""
        nonlocal t0
        tt, xx = step(T)
        ts.append(t0 + tt)
        xs.append(xx)
        t0 += T
        slip = bool(o.stop_on_slip and has_slipped(xx, sep, N, o))
        return slip, bool(not slip and o.stop_on_settle and has_settled(xx, sep, N, o))

    for T in chunks(t_end - t_clear, o):
        slipped, settled = advance(T)
        if slipped or settled:
            return slipped, settled
    slipped = settled = False
    while not (slipped or settled) and t0 < o.extend * t_end - REACHED_TIME and \
            is_decaying(np.concatenate(ts), np.vstack(xs), N, t_clear, sep.x[N:]):
        slipped, settled = advance(min(o.max_chunk, o.extend * t_end - t0))
    return slipped, settled


def _horizon_note(sc, t, t_end, settled, slipped) -> str:
    """What the horizon did: extended past t_end (and why), or reached while still moving."""
    if t_end is None or settled or slipped or t.size == 0:
        return ""
    sigma = -float(np.max(sc.sep_post.eigenvalues.real))
    why = f"slowest mode of the post-fault SEP sigma = {sigma:.3g} 1/s (1/sigma = " \
          f"{1 / sigma:.3g} s)" if sigma > 0 else "no decaying mode"
    if t[-1] > t_end + REACHED_TIME:
        return f"extended to {t[-1]:.3g} s: still decaying at t_end = {t_end:g} s; {why}"
    return f"still decaying at t_end = {t_end:g} s ({why}): a longer horizon shows it settle"


def finish(sim, sc, t, X, t_clear, i_clear, status, msg, slipped_early, energy, with_energy,
            formulation, extra=None, settled_early=False, t_end=None,
            modes: list | None = None) -> Trajectory:
    """The Trajectory of a run: its outcome, message and energy data; ``modes``: the
    limiters' mode at every output (the run's LimiterTrace log)."""
    m, o = sim.model, sim.opt
    if m.switching and status == RunStatus.success:
        log = modes
        M = np.array(log) if log is not None and len(log) == t.size else None
        try:
            extra = dict(extra or {}, limiter=limiter_record(m, sc, t, X, i_clear, M))
        except NumericalError as exc:
            status, msg = RunStatus.failed, str(exc)
    if status != RunStatus.success:
        outcome = Outcome.integration_failed
    elif sc.post_sep != "stable":
        # no stable post-fault SEP to classify against: the run says what it did
        outcome = Outcome.no_post_fault_sep if sc.post_sep == "absent" else \
            Outcome.post_fault_sep_unstable
    elif settled_early:
        outcome = Outcome.returned_to_sep
    else:
        outcome = classify(m, sc.sep_post, t, X, status, slipped_early, o)
    V = lam = rmax = wn = None
    if with_energy and status == RunStatus.success and sc.post_sep == "stable":
        V, lam, rmax, wn = annotate(m, sc.sep_post, X, energy)
    note = "" if status != RunStatus.success or outcome in (
        Outcome.pole_slip, Outcome.no_slip_undamped, Outcome.no_post_fault_sep,
        Outcome.post_fault_sep_unstable) else \
        _horizon_note(sc, t, t_end, settled_early, slipped_early)
    if sc.post_sep != "stable":
        extra = dict(extra or {}, max_angle_deg=_excursion_deg(m, sc, X))
        msg = _no_sep_message(sc, t, X, extra["max_angle_deg"], msg, o)
    if not msg:
        msg = {Outcome.returned_to_sep: "returned to the post-fault SEP",
               Outcome.other_equilibrium: "settled at another equilibrium (e.g. shifted by 2 pi)",
               Outcome.pole_slip: "an angle slipped by more than the slip angle (2 pi)",
               Outcome.sustained_oscillation: "no convergence within the horizon",
               Outcome.integration_failed: "integration failed",
               Outcome.no_slip_undamped: "no angle slipped within the horizon; the post-fault "
               "SEP is undamped (marginal), so the run never settles: stable by simulation, "
               "not a proof",
               Outcome.no_post_fault_sep: "no post-fault equilibrium",
               Outcome.post_fault_sep_unstable: "the post-fault equilibrium is not "
               "small-signal stable"}[outcome]
    msg = f"{msg}; {note}" if note else msg
    return Trajectory(t=t, x=X, state_names=m.state_names, t_clear=t_clear, fault=sc.fault,
                      outcome=outcome, status=status, message=msg, formulation=formulation,
                      V=V, lambda_min=lam, r_max=rmax, omega_L_norm=wn, i_clear=i_clear,
                      extra=extra or {})


def _excursion_deg(m: Model, sc: Scenario, X: np.ndarray) -> float:
    """The largest angle excursion (degrees) from the angle reference of ``sc``."""
    return float(np.degrees(np.max(np.abs(X[:, :m.N] - sc.sep_post.delta))))


def _no_sep_message(sc: Scenario, t, X, deg: float, msg: str, o: SimOptions) -> str:
    """A run without a stable post-fault SEP: what is wrong with it, and what the run did
    (its angle excursion, a slip) beside any failure message."""
    ref = "the pre-fault SEP" if sc.post_sep == "absent" else "the unstable equilibrium"
    slipped = bool(np.any(np.abs(X[:, :sc.sep_post.delta.size] - sc.sep_post.delta)
                          > o.slip_angle))
    did = (f"run anyway from the pre-fault SEP to t = {t[-1]:.4g} s: largest angle "
           f"excursion {deg:.1f} deg from {ref}"
           + (f", beyond the slip angle ({np.degrees(o.slip_angle):g} deg)" if slipped else ""))
    return "; ".join(x for x in (post_sep_words(sc.fault, sc.post_sep, sc.sep_post), did, msg)
                     if x)
