"""The confirmation by post-fault simulation (docs/method.md C11, C17): a run from the
state at clearing until it enters the proved ellipsoid of :mod:`energyfn.analysis.certificate`
(stable, a proof), an angle slips (unstable), or the horizon passes (undecided); with an
undamped post-fault SEP, no certificate, the horizon simulated for a slip. The result is a
:class:`~energyfn.verdict.status.ConfirmationResult`, which
:func:`~energyfn.verdict.status.confirmation_verdict` turns into a verdict.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..tolerances import CONFIRM_TOL, SAME_INSTANT
from ..analysis.certificate import LocalCertificate, idle_certificate
from ..errors import NumericalError
from ..simulation.classify import has_slipped
from ..simulation.options import chunks
from ..simulation.scenario import Scenario
from ..simulation.simulate import Simulator, segment_simulator
from ..simulation.switching import LimiterTrace
from .status import ConfirmationResult


@dataclass(frozen=True)
class Confirmation:
    result: ConfirmationResult      # how the run ended (:func:`confirmation_verdict` reads it)
    t: float                        # post-fault time when decided (or the horizon)
    message: str

    @property
    def certified(self) -> bool | None:
        """True: reached the certified ellipsoid; False: slipped; None: neither."""
        if self.result is ConfirmationResult.entered:
            return True
        return False if self.result is ConfirmationResult.slipped else None

    @property
    def no_slip(self) -> bool:
        """Undamped (marginal) SEP: no slip within the horizon, "stable by simulation",
        not a proof."""
        return self.result is ConfirmationResult.no_slip


ENTRY_MARGIN = 0.05         # entry needs sqrt(W/c) <= 1 - ENTRY_MARGIN on the run itself
RECHECK_FACTOR = 10.0       # the re-check runs at tolerances this much tighter
MAX_RECHECKS = 4
MAX_CHUNK = 16.0            # the confirming run's segments grow to this length (s)


HORIZON_TIME_CONSTANTS = 12.0   # the horizon: this many time constants of the slowest mode
#                                 (ACTIVSg2000 fault1010_trip: runs cleared at 0.25-0.275 s
#                                 enter the certified ellipsoid at 102-105 s, past 6 of them,
#                                 96 s; the confirmed CCT stopped at 0.187 s there)


def default_horizon(sc: Scenario) -> float:
    """HORIZON_TIME_CONSTANTS time constants of the slowest mode of the post-fault SEP,
    clipped to 20-600 s; 20 s for an undamped (marginal) SEP, whose sigma is round-off of
    either sign."""
    if sc.sep_post.marginal:
        return 20.0
    sigma = -float(np.max(sc.sep_post.eigenvalues.real))
    return float(np.clip(HORIZON_TIME_CONSTANTS / sigma, 20.0, 600.0)) if sigma > 0 \
        else 20.0


def confirm(sim: Simulator, sc: Scenario, x0: np.ndarray, cert: LocalCertificate, *,
            t_clear: float | None = None, horizon: float | None = None,
            chunk: float = 0.25, points: int = 25,
            trace: LimiterTrace | None = None) -> Confirmation:
    """Post-fault simulation from ``x0`` until it enters the proved ellipsoid (stable, a
    proof), an angle slips by 2 pi (unstable), or ``horizon`` passes (undecided; default
    :func:`default_horizon`).

    Integration error is counted: a sample counts as entry only with ``ENTRY_MARGIN`` to
    spare, and it is re-checked by a run ``RECHECK_FACTOR`` times tighter (from the pre-
    fault SEP through the fault when ``t_clear`` is given, else from ``x0``); the two runs'
    difference d (in sqrt(W/c)) estimates the loose run's error, and entry is accepted only
    if the tight point is inside by more than d.

    On the reduced ODE the run is first made at CONFIRM_TOL (its re-check still
    RECHECK_FACTOR times tighter than the simulator's own tolerances); anything but a proved
    entry, or a horizon passed with no re-check tried (undecided), is decided again at the
    simulator's own tolerances, so that no proof or slip rests on the looser run alone.

    ``trace``: with current limiters, the chain x0 ends (its mode at x0 starts the run)."""
    trace = LimiterTrace() if trace is None else trace
    horizon = default_horizon(sc) if horizon is None else horizon
    sim = segment_simulator(sim)
    cert = idle_certificate(sim.model, sc.sep_post, cert)
    if not cert.proved:
        if sc.sep_post.marginal:
            return _undamped(sim, sc, x0, horizon, trace)
        return Confirmation(ConfirmationResult.no_proved_region, 0.0,
                            f"no proved region: {cert.message}")
    fast = confirm_simulator(sim)
    if fast is not sim:
        # the re-check stays RECHECK_FACTOR tighter than the simulator's own tolerances, not
        # the looser run's: the proof's integration-error estimate is the same either way
        res = _confirm(fast, sc, x0, cert, t_clear, horizon, chunk, points, sim, trace)
        if res.result in (ConfirmationResult.entered, ConfirmationResult.horizon):
            return res
    return _confirm(sim, sc, x0, cert, t_clear, horizon, chunk, points, sim, trace)




def confirm_simulator(sim: Simulator) -> Simulator:
    """``sim`` at CONFIRM_TOL where that is looser (the reduced ODE without limiters; the
    network DAE keeps DAE_SEGMENT_TOL), else ``sim`` itself."""
    o = sim.opt
    if sim.formulation != "reduced" or sim.model.switching or \
            (o.rtol >= CONFIRM_TOL[0] and o.atol >= CONFIRM_TOL[1]):
        return sim
    return Simulator(sim.model, "reduced", pll=sim.pll, options=replace(
        o, rtol=max(o.rtol, CONFIRM_TOL[0]), atol=max(o.atol, CONFIRM_TOL[1])))


def _confirm(sim: Simulator, sc: Scenario, x0: np.ndarray, cert: LocalCertificate,
             t_clear: float | None, horizon: float, chunk: float, points: int,
             base: Simulator | None = None, trace: LimiterTrace | None = None):
    """The loop of :func:`confirm` on one simulator: a Confirmation whose result is entered,
    slipped, horizon (no re-check tried), recheck_failed or integration_failed. The re-check
    runs RECHECK_FACTOR tighter than ``base`` (default sim)."""
    N = sim.model.N
    x = np.asarray(x0, float)
    tight = None
    rechecks, need = 0, 1.0 - ENTRY_MARGIN
    t0 = 0.0
    tt, xx = np.array([0.0]), x[None, :]
    while True:
        lv = np.sqrt(cert.level(xx))
        if np.any(lv <= need):
            k = int(np.argmax(lv <= need))          # the first sample inside with margin
            tight = tight or _tight_rerun(base or sim, sc, x0, t_clear)
            ok, d = _recheck(tight, cert, t0 + tt[k], xx[k])
            if ok:
                msg = (f"the post-fault trajectory reaches the proved neighbourhood of the "
                       f"SEP (sqrt(W/c) = {lv[k]:.3f}, integration error estimate {d:.1e})")
                return Confirmation(ConfirmationResult.entered, float(t0 + tt[k]), msg)
            rechecks += 1
            need = min(need, lv[k]) * 0.5       # look deeper next time
            if rechecks >= MAX_RECHECKS:
                return Confirmation(ConfirmationResult.recheck_failed, float(t0 + tt[k]),
                                    "entry into the proved region not confirmed by the "
                                    "tighter re-run")
        if np.any(np.abs(xx[:, :N] - sc.sep_post.delta) > 2 * np.pi):
            return Confirmation(ConfirmationResult.slipped, float(t0 + tt[-1]),
                                "an angle slips by 2 pi after clearing")
        if t0 >= horizon - SAME_INSTANT:
            return Confirmation(ConfirmationResult.recheck_failed if rechecks else
                                ConfirmationResult.horizon, horizon,
                                f"no decision within {horizon:g} s after clearing")
        x = xx[-1]
        T = min(chunk, horizon - t0)
        try:
            tt, xx = sim.segment(sc, "post", x, T, points, trace)
        except NumericalError as exc:
            msg = f"post-fault integration failed: {exc}"
            return Confirmation(ConfirmationResult.integration_failed, t0, msg)
        tt = tt - T
        t0 += T
        chunk = min(2 * chunk, MAX_CHUNK)


def _undamped(sim: Simulator, sc: Scenario, x0: np.ndarray, horizon: float,
              trace: LimiterTrace | None = None) -> Confirmation:
    """An undamped (marginal) post-fault SEP has no Lyapunov ellipsoid and a run never
    settles: simulate the horizon; a slip is unstable, none is 'stable by simulation'."""
    x, t0 = np.asarray(x0, float), 0.0
    for T in chunks(horizon, sim.opt):
        try:
            _, xx = sim.segment(sc, "post", x, T, 25, trace)
        except NumericalError as exc:
            return Confirmation(ConfirmationResult.integration_failed, t0,
                                f"post-fault integration failed: {exc}")
        t0 += T
        if has_slipped(xx, sc.sep_post, sim.model.N, sim.opt):
            return Confirmation(ConfirmationResult.slipped, t0,
                                "an angle slips by the slip angle after clearing")
        x = xx[-1]
    return Confirmation(ConfirmationResult.no_slip, horizon, f"undamped post-fault SEP (no "
                        f"certificate): no angle slipped within {horizon:g} s")


def _tight_rerun(sim: Simulator, sc: Scenario, x0: np.ndarray, t_clear: float | None):
    """A Simulator RECHECK_FACTOR times tighter (same formulation) and the start of its
    post-fault run."""
    o = sim.opt
    ts = Simulator(sim.model, sim.formulation, options=replace(
        o, rtol=o.rtol / RECHECK_FACTOR, atol=o.atol / RECHECK_FACTOR))
    x, trace = np.asarray(x0, float), LimiterTrace()
    if t_clear is not None and t_clear > 0:
        x = ts.segment(sc, "fault", sc.sep_pre.x, t_clear, 1, trace)[1][-1]
    return {"sim": ts, "sc": sc, "x": x, "t": 0.0, "trace": trace}


def _recheck(tight: dict, cert: LocalCertificate, t: float, x_loose: np.ndarray):
    """(accepted, d): the tight run advanced to post-fault time t, compared with x_loose."""
    sim = tight["sim"]
    if t > tight["t"]:
        try:
            tight["x"] = sim.segment(tight["sc"], "post", tight["x"], t - tight["t"], 1,
                                     tight["trace"])[1][-1]
        except NumericalError:
            return False, np.inf
        tight["t"] = t
    elif t < tight["t"]:
        return False, np.inf
    d = float(np.sqrt(max(cert.level((tight["x"] - x_loose + cert.x_s)[None, :])[0], 0.0)))
    lv = float(np.sqrt(cert.level(tight["x"][None, :])[0]))
    return lv + d < 1.0, d
