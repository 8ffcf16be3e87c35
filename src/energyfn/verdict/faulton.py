"""The dense fault-on trajectory and its first exit from the energy estimate (docs/method.md C10).

The estimate of the region of attraction is the connected component of {V < V_cr} that
contains the SEP, intersected with the SEP's component of Omega. A continuous fault-on
trajectory is inside it at t_c only if it never left it on [0, t_c]: V(x_f(t)) < V_cr,
lambda_min(M(delta_f(t))) > 0 and no angle has turned by pi, for every t <= t_c. So
"predicted stable at t_c" <=> t_c < t_exit, and the energy CCT is t_exit. V(t_c) alone can
be far below V_cr after a slip (V has linear terms). With the tef a state outside Omega
counts as inside while the post-fault damping dissipates at it (C10).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

from ..tolerances import SAME_INSTANT, SAME_SAMPLE
from ..analysis.energy import EnergyFunction
from ..errors import NumericalError
from ..model.limits import mode_of, rhs_along
from ..simulation.annotate import energy_along
from ..simulation.scenario import Scenario
from ..simulation.simulate import Simulator, segment_simulator
from .status import ExitReason
from ..simulation.switching import LimiterTrace

EXIT_STRIDE = 10       # the first exit's coarse pass: every 10th sample (10 ms), then every
#                        sample of the windows near the level and of the last one (C10)
EXIT_BATCH = 16        # coarse samples evaluated together (the map size at scale)
NEAR = 0.9             # a coarse window is searched sample by sample where V at one of its
#                        ends reaches NEAR V_cr, or lambda_min(M) falls below (1 - NEAR) of
#                        its value at the first sample: an excursion out and back needs a
#                        fast change there


class AlongSamples:
    """V (post-fault), lambda_min(M(delta)) and the damping part of dW/dt at the samples of a
    trajectory, evaluated where first asked for and kept: the first exit needs them every
    10th sample up to itself and at every sample only near it (at 393 devices V and M cost
    about 7 ms per sample; the fault-on trajectory is integrated to the exit point, about
    twice as far as the first exit on ACTIVSg2000). ``evaluate(idx)`` gives the three at the
    sample indices ``idx``; ``damping``: whether the third is there (None without a damping
    part: the paper's V)."""

    def __init__(self, evaluate: Callable[[np.ndarray], tuple], size: int, damping: bool):
        self._evaluate, self.size, self.damping = evaluate, size, damping
        self._known = np.zeros(size, dtype=bool)
        self._V, self._lam = np.full(size, np.nan), np.full(size, np.nan)
        self._inj: np.ndarray | None = None

    @classmethod
    def known(cls, V: np.ndarray, lam: np.ndarray, injection: np.ndarray | None
              ) -> "AlongSamples":
        """Arrays already evaluated at every sample."""
        return cls(lambda idx: (V[idx], lam[idx], None if injection is None else
                                injection[idx]), len(V), injection is not None)

    def at(self, idx) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(V, lambda_min, injection) at the sample indices ``idx``."""
        idx = np.asarray(idx, dtype=int)
        new = np.unique(idx[~self._known[idx]])
        if new.size:
            V, lam, inj = self._evaluate(new)
            self._V[new], self._lam[new] = V, lam
            if inj is not None:
                if self._inj is None:
                    self._inj = np.full(self.size, np.nan)
                self._inj[new] = inj
            self._known[new] = True
        return self._V[idx], self._lam[idx], None if self._inj is None else self._inj[idx]

    def upto(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(V, lambda_min, injection) at samples 0..k-1 (k is clipped to the samples)."""
        return self.at(np.arange(min(k, self.size)))


@dataclass(frozen=True)
class FaultOn:
    """The fault-on trajectory sampled densely, with the post-fault energy data along it
    (``energy``: evaluated where first needed; ``V``, ``lambda_min``, ``injection`` give
    them at every sample)."""

    t: np.ndarray
    x: np.ndarray                   # (len(t), nx)
    energy: AlongSamples            # post-fault V, lambda_min(M(delta)) (+inf without GFL)
    #                                 and the damping part below
    slip: np.ndarray                # max_i |delta_i - delta_i^s| (post-fault SEP)
    modes: np.ndarray | None = None     # current-limiter mode per sample (C20)
    # exact dV/dt along the fault-on flow (grad V . f_fault) at sample k, computed where it
    # is used (the two samples around a crossing): at 393 devices grad V and f cost 48 of
    # the 64 ms per sample of the energy data (C10)
    _dvdt: Callable[[int], float] | None = field(default=None, repr=False, compare=False)

    @property
    def V(self) -> np.ndarray:
        """Post-fault V at every sample."""
        return self.energy.upto(self.t.size)[0]

    @property
    def lambda_min(self) -> np.ndarray:
        """lambda_min(M(delta)) at every sample (+inf without GFL)."""
        return self.energy.upto(self.t.size)[1]

    @property
    def injection(self) -> np.ndarray | None:
        """The post-fault damping part of dW/dt at each sample outside Omega (tef, C18 item
        2; NaN inside Omega, None for the paper's V): > 0 where the velocity-dependent
        terms would inject energy after clearing."""
        return self.energy.upto(self.t.size)[2]

    def dV_at(self, k: int) -> float:
        """dV/dt = grad V . f_fault at sample ``k`` (exact, in the sample's limiter mode)."""
        v = float(self._dvdt(k))
        if not np.isfinite(v):
            raise NumericalError(f"dV/dt along the fault-on trajectory is not finite at "
                                 f"t = {self.t[k]:.4g} s")
        return v

    def state_at(self, sim: Simulator, sc: Scenario, t: float,
                 trace: LimiterTrace | None = None) -> np.ndarray:
        """x_f(t), integrated exactly from the nearest earlier sample (in its limiter mode);
        ``trace`` receives the limiters' mode at x_f(t), for a run that continues from it."""
        k = int(np.searchsorted(self.t, t, side="right") - 1)
        dt = t - self.t[k]
        if dt <= SAME_SAMPLE:
            return self.x[k].copy()
        if self.modes is None:
            return segment_simulator(sim).segment(sc, "fault", self.x[k], dt, 1, trace)[1][-1]
        return sim.integrate(self.x[k], dt, sc.p_fault, sc.sep_pre.iref, sc.net_fault, 1,
                             self.modes[k], trace)[1][-1]


def fault_on(sim: Simulator, sc: Scenario, E: EnergyFunction, t_max: float, *,
             chunk: float = 0.1, points: int = 100, stop_slip: float = np.pi,
             stop_V: float | None = None,
             until: Callable[[np.ndarray], bool] | None = None) -> FaultOn:
    """Integrate the fault-on system from the pre-fault SEP up to ``t_max`` (1 ms samples).

    Stops early once an angle has turned by ``stop_slip`` and (if given) V >= ``stop_V``
    (``stop_slip=inf``: on V alone): nothing after the first exit changes a verdict; or
    once ``until(x)`` holds at the end of a chunk (the exit point's basin test, C14).
    """
    x = sc.sep_pre.x.copy()
    ts, xs = [np.array([0.0])], [x[None, :]]
    t0 = 0.0
    N = sim.model.N
    ds = sc.sep_post.delta
    trace = LimiterTrace(log=[] if sim.model.switching else None)  # limiters' modes (C20)
    seg = segment_simulator(sim)        # the DAE at scale (sim itself with limiters)
    while t0 < t_max - SAME_INSTANT:
        T = min(chunk, t_max - t0)
        tt, xx = seg.segment(sc, "fault", x, T, points, trace)
        ts.append(t0 + tt)
        xs.append(xx)
        x = xx[-1]
        t0 += T
        turned = (not np.isfinite(stop_slip)) or np.max(np.abs(xx[:, :N] - ds)) > stop_slip
        reached = stop_V is None or np.max(sim.model.many(E.fns.V, xx, *E.bound)[0]) >= stop_V
        if (turned and reached) or (until is not None and until(x)):
            break
    t = np.concatenate(ts)
    X = np.vstack(xs)
    slip = np.max(np.abs(X[:, :N] - ds), axis=1)
    M = _fault_on_modes(sim, sc, X, trace.log)
    damping = bool(E.fns.damping is not None and sim.model.n)
    return FaultOn(t, X, AlongSamples(_energy_data(sim, E, X, damping), t.size, damping),
                   slip, M, _dvdt=_dvdt(sim, sc, E, X, M))


def _energy_data(sim: Simulator, E: EnergyFunction, X: np.ndarray, damping: bool):
    """idx -> V, lambda_min(M) and the damping part (only outside Omega: inside, the
    damping dissipates at every velocity, NaN there; a non-finite value outside stays NaN
    and counts as an exit, first_exit) at the samples idx; never a silent NaN in V or
    lambda_min."""
    model = sim.model

    def evaluate(idx: np.ndarray):
        Xb = X[idx]
        V, lam, _ = energy_along(E, Xb, with_rmax=False)
        if not np.all(np.isfinite(V)):
            raise NumericalError("V along the fault-on trajectory is not finite")
        if np.any(np.isnan(lam)):
            raise NumericalError("lambda_min(M(delta)) along the fault-on trajectory is "
                                 "not finite (M of the damping region Omega, eq. 36)")
        inj = None
        if damping:
            inj, out = np.full(idx.size, np.nan), lam <= 0
            if np.any(out):
                inj[out] = model.many(E.fns.damping, Xb[out], *E.bound)[0][:, 0, 0]
        return V, lam, inj
    return evaluate


def _fault_on_modes(sim: Simulator, sc: Scenario, X: np.ndarray, log: list | None
                    ) -> np.ndarray | None:
    """The limiters' mode the integration used at each fault-on sample, from the run's
    ``log`` of the modes at every output after the first (None without limiters)."""
    model = sim.model
    if not model.switching:
        return None
    first = mode_of(model, X[0], sc.p_fault, sc.sep_pre.iref, sc.net_fault)
    return np.array([first] + list(log))


def _dvdt(sim: Simulator, sc: Scenario, E: EnergyFunction, X: np.ndarray, M):
    """k -> grad V(x_k) . f_fault(x_k), f in the limiters' mode of sample k."""
    model, iref = sim.model, sc.sep_pre.iref

    def at(k: int) -> float:
        x = X[k:k + 1]
        g = model.many(E.fns.grad_V, x, *E.bound)[0][0, :, 0]
        f = rhs_along(model, x, sc.p_fault, iref, sc.net_fault,
                      None if M is None else M[k:k + 1])[0]
        return float(g @ f)
    return at


@dataclass(frozen=True)
class Exit:
    """First exit of the fault-on trajectory from the certified estimate."""

    t: float | None                 # None: no exit up to the end of the trajectory
    reason: ExitReason
    t_end: float                    # how far the trajectory was searched
    injection: bool = False         # "omega": also where the damping injects energy (tef)

    @property
    def message(self) -> str:
        om = "the fault-on trajectory leaves the damping region Omega" + (
            " where the post-fault damping injects energy" if self.injection else "")
        return {ExitReason.V_cr: "V reaches V_cr on the fault-on trajectory",
                ExitReason.omega: om,
                ExitReason.slip: "an angle turns by pi during the fault",
                ExitReason.none: f"the fault-on trajectory stays inside up to "
                                 f"{self.t_end:.3g} s"}[self.reason]


def first_exit(fo: FaultOn, V_cr: float, *, require_omega: bool = True,
               slip: float = np.pi, at_state: bool = False) -> Exit:
    """Earliest t where V reaches V_cr (cubic Hermite root with the exact dV/dt), or the
    trajectory leaves the damping region / turns an angle by ``slip`` (the last sample
    before, 1 ms). The damping region is Omega (lambda_min(M(delta)) > 0); with
    ``at_state`` (the tef with a V_cr of the fault's own, pebs or cuep: C10) a state
    outside Omega still counts as inside while the post-fault damping at that state
    dissipates (``fo.injection`` <= 0): Omega asks it of every velocity, the state has
    one. V and the damping region are looked at every EXIT_STRIDE samples up to the first
    that is out, then at every sample of the windows between coarse samples that come
    near the level or Omega's edge (NEAR) and of the last one: an excursion out and back
    within 10 ms that starts and ends far from both is not seen (on the bundled grids the
    exits are those of every sample)."""
    t, K = fo.t, fo.t.size
    ks = _first(fo.slip > slip)                     # dense: the slip costs nothing
    state = at_state and require_omega and fo.energy.damping

    def hits(idx):
        """V at or above V_cr, outside the damping region: masks at the samples idx."""
        V, lam, inj = fo.energy.at(idx)
        out = lam <= 0 if require_omega else np.zeros(idx.size, dtype=bool)
        if state:   # inside only where the damping is known to dissipate: NaN is outside
            out &= ~(inj <= 0)
        return V >= V_cr, out

    # coarse pass every EXIT_STRIDE samples, up to the first that is out (or past a slip)
    coarse = np.unique(np.r_[np.arange(0, K, EXIT_STRIDE), K - 1])
    c = None
    for j in range(0, coarse.size, EXIT_BATCH):
        idx = coarse[j:j + EXIT_BATCH]
        if ks is not None and idx[0] > ks:
            break
        hv, ho = hits(idx)
        q = _first(hv | ho)
        if q is not None:
            c = int(idx[q])
            break
    cands = [] if ks is None else [(t[max(ks - 1, 0)], ExitReason.slip)]
    if c is None or (ks is not None and ks < c):
        c = ks          # an exit before the slip lies between the last coarse sample and it
    if c is not None:
        # every sample of the windows between coarse samples that come near the level
        # (or near the edge of Omega), then of the window that ends at c: the first window
        # with a sample out holds the exit
        for lo, hi in _windows(fo, coarse, c, V_cr, require_omega):
            idx = np.arange(lo, hi + 1)
            hv, ho = hits(idx)
            if not (hv.any() or ho.any()):
                continue
            k = _first(hv)
            if k is not None:
                k = int(idx[k])
                cands.append((_hermite_root(fo, k, V_cr) if k > 0 else 0.0,
                              ExitReason.V_cr))
            k = _first(ho)
            if k is not None:
                cands.append((t[max(int(idx[k]) - 1, 0)], ExitReason.omega))
            break
    if not cands:
        return Exit(None, ExitReason.none, float(t[-1]))
    tx, why = min(cands)
    return Exit(float(tx), why, float(t[-1]), why is ExitReason.omega and state)


def _windows(fo: FaultOn, coarse: np.ndarray, c: int, V_cr: float, omega: bool):
    """(first, last) sample of each window between coarse samples, in order up to the one
    that ends at sample c: those near the level or Omega's edge, and the last one."""
    j = int(np.searchsorted(coarse, c))
    ends = coarse[:j + 1] if j < coarse.size and coarse[j] == c else np.r_[coarse[:j], c]
    V, lam, _ = fo.energy.at(ends)
    lam0 = lam[0]
    near = V >= NEAR * V_cr
    if omega and np.isfinite(lam0) and lam0 > 0:
        near |= lam <= (1 - NEAR) * lam0
    for i in range(1, ends.size):
        if near[i - 1] or near[i] or i == ends.size - 1:
            yield int(ends[i - 1]) + 1, int(ends[i])
    if ends.size == 1:
        yield 0, int(ends[0])


def _first(mask: np.ndarray) -> int | None:
    if mask.size == 0:
        return None
    k = int(np.argmax(mask))
    return k if mask[k] else None


def _hermite_root(fo: FaultOn, k: int, level: float) -> float:
    h = fo.t[k] - fo.t[k - 1]
    v0, v1 = fo.energy.at([k - 1, k])[0]
    d0, d1 = fo.dV_at(k - 1) * h, fo.dV_at(k) * h

    def herm(s):
        return ((2 * s**3 - 3 * s**2 + 1) * v0 + (s**3 - 2 * s**2 + s) * d0
                + (-2 * s**3 + 3 * s**2) * v1 + (s**3 - s**2) * d1 - level)

    if herm(0.0) * herm(1.0) > 0:
        return float(fo.t[k - 1])
    return float(fo.t[k - 1] + h * brentq(herm, 0.0, 1.0, xtol=1e-12))



__all__ = ["AlongSamples", "FaultOn", "fault_on", "Exit", "first_exit"]
