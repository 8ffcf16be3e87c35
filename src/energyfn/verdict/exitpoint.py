"""The exit point of the fault-on trajectory and the controlling UEP (docs/method.md C14).

The exit point is where the fault-on trajectory leaves the basin of the SEP of the reduced
angle flow of the post-fault system; the reduced flow from there runs close to the stable
manifold of the controlling UEP, and Newton from its minimum-gradient point finds it.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..tolerances import ANGLE_FLOW_TOL, BASIN_FLOW_TOL, SAME_EQUILIBRIUM
from ..analysis.energy import EnergyFunction
from ..analysis.equilibria import Equilibrium, solve_equilibrium, wrap
from ..errors import Status
from .faulton import FaultOn
from ..model import coi as coi_rule
from ..model.model import Model
from ..simulation.options import EXPAND_MAX_N
from ..simulation.scenario import Scenario
from ..simulation.simulate import Simulator

@dataclass(frozen=True)
class ControllingUEP:
    eq: Equilibrium | None
    V: float | None
    t_exit_point: float | None      # time of the exit point on the fault-on trajectory
    message: str = ""
    V_exit: float | None = None     # potential energy V(delta, 0) at the exit point (PEBS)
    status: Status = Status.ok      # integration_failed: a basin test could not decide


class _BasinTestFailed(Exception):
    """The reduced angle flow of a basin test could not be integrated."""


FLOW_POINTS = 200
COARSE = 100        # the exit point's coarse scan: every 100 samples (fault_on's chunks)
FINE = 5            # then the bracket of 5 samples (5 ms) that the bisection starts from
BASIN_SPAN = 1.0    # the basin test: the reduced flow over one span (its time scale P[0])
BASIN_RADIUS = 0.1  # ends within 0.1 rad of the SEP in every angle (C14)
EXIT_TOL = 1e-4     # the exit point's time, bisected to 0.1 ms


def _angle_flow(model: Model):
    """CVODES integrator of the reduced angle flow d(delta)/ds = omega_b [K_P u_q; dP/(D+J)]
    of the post-fault system (the overdamped limit of (10) and (13): the same equilibria),
    with FLOW_POINTS outputs, and the mapped mismatch norm. Built once per symbolic model."""
    key = "angle_flow"
    if key not in model.memo:
        n, m, N = model.n, model.m, model.N
        d = ca.MX.sym("d", N)
        L = model.layout
        P = ca.MX.sym("P", L.n_packed(model.net0.size))
        _, p, iref, net = L.unpack(P)
        KP, J, D = (p[L.param(k)] for k in ("gfl.KP", "gfm.J", "gfm.D"))
        # 1/(D + J): the overdamped 1/D where D dominates, finite for D = 0 (any positive
        # diagonal scaling keeps the equilibria)
        sM = 1 / (D + J)
        scale = ca.vertcat(KP, sM) if n and m else (KP if n else sM)
        if model.coi:
            r = _coi_residual(model, d, p, iref, net, sM, J, D)
        else:
            r = model.eq_residual.call([d, p, iref, net], True, False)[0]     # inlined
        ode = P[0] * model.omega_b * scale * r
        grid = np.linspace(0, 1, FLOW_POINTS + 1)[1:].tolist()
        small = model.N <= EXPAND_MAX_N
        # the flow's Jacobian is dense (the Kron-reduced couplings): above the SX sizes
        # LAPACK's LU, not CasADi's default sparse QR (ACTIVSg2000, 393 angles: a basin
        # test 1.27 -> 0.42 s, the same end point to 1e-13; bench_linsolve.py --basin)
        ls = {} if small else {"linear_solver": "lapacklu"}
        F = ca.integrator("angle_flow", "cvodes", {"x": d, "p": P, "ode": ode}, 0.0, grid,
                          {"abstol": ANGLE_FLOW_TOL[1], "reltol": ANGLE_FLOW_TOL[0],
                           "max_num_steps": 20000,
                           "expand": small, **ls})
        # the packed parameters (the Kron-reduced network: 311,338 numbers on ACTIVSg2000)
        # passed once, not repeated per point: a broadcast copy made this map 3.3 s of a
        # 3.6 s flow there; 0.32 s so, the same values
        rn = ca.Function("rnorm", [d, P], [ca.norm_2(r)]).map(
            "rnorm_map", "serial", FLOW_POINTS, [1], [])
        # the basin test needs only the end point (one output, looser tolerances)
        F1 = ca.integrator("angle_flow_end", "cvodes", {"x": d, "p": P, "ode": ode}, 0.0,
                           [1.0], {"abstol": BASIN_FLOW_TOL[1], "reltol": BASIN_FLOW_TOL[0],
                                  "max_num_steps": 20000,
                                  "expand": small, **ls})
        model.memo[key] = (F, rn, F1)
    return model.memo[key]


def _coi_residual(model: Model, d, p, iref, net, sM, J, D):
    """With no infinite bus (C23): the residual [u_q; P_ref - P_M - k w] with the frame
    unknown w(delta) chosen so that the flow keeps sum(J delta_M) fixed, k = D (J when
    every D = 0, :func:`energyfn.model.coi.equilibrium_weights`). Its zeros on the
    hyperplane are the equilibria, each with its own w; it is the overdamped limit of the
    centre-of-inertia dynamics (for scale 1/D: delta_M' = omega_b ((P_ref - P_M) / D -
    omega_COI))."""
    n, N = model.n, model.N
    r0 = model.eq_residual.call([ca.vertcat(d, 0), p, iref, net], True, False)[0][:N]
    k = coi_rule.equilibrium_weights(J, D)
    w = ca.dot(J * sM, r0[n:]) / ca.dot(J * sM, k)
    return ca.vertcat(r0[:n], r0[n:] - k * w)


def _flow(model: Model, sep: Equilibrium, d0: np.ndarray, span: float):
    F, rn, _ = _angle_flow(model)
    pv = model.layout.pack(span, sep.p, sep.iref, sep.net)
    try:
        D = np.asarray(F(x0=d0, p=pv)["xf"])
    except RuntimeError:
        return None, None
    return D, np.asarray(rn(D, pv)).ravel()


def angle_flow_end(model: Model) -> ca.Function:
    """The basin test's integrator: the reduced angle flow's end point after the span P[0]
    (parameters packed as the model's layout packs them); the sensitivities differentiate
    through it (the exit point's smooth condition, C14)."""
    return _angle_flow(model)[2]


def angle_flow_samples(model: Model, sep: Equilibrium, d0: np.ndarray, span: float
                       ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The reduced angle flow from d0 at FLOW_POINTS instants of (0, span] (columns) and
    the mismatch ||r|| at each; (None, None) where it fails to integrate."""
    return _flow(model, sep, d0, span)


def _returns(model: Model, sep: Equilibrium, d0: np.ndarray,
             span: float = BASIN_SPAN) -> bool:
    """The reduced angle flow from d0 ends at the SEP itself (not a 2 pi copy)."""
    F1 = _angle_flow(model)[2]
    try:
        end = np.asarray(F1(x0=d0, p=model.layout.pack(span, sep.p, sep.iref, sep.net))["xf"])
    except RuntimeError as exc:
        # neither "returns" nor "does not return": moving the exit point on a failed
        # integration would change V_cr silently
        raise _BasinTestFailed(str(exc).splitlines()[-1]) from None
    return bool(np.max(np.abs(end[:, -1] - sep.delta)) < BASIN_RADIUS)


class BasinTest:
    """The reduced-flow basin test of one post-fault SEP, memoised on the angles: the
    fault-on integration (``fault_on(until=basin.left)``, which stops a chunk after the
    trajectory has left the basin) and the exit point's scan share its results."""

    def __init__(self, model: Model, sep: Equilibrium):
        self.model, self.sep = model, sep
        self._memo: dict[bytes, bool] = {}

    def returns(self, d0: np.ndarray) -> bool:
        """The reduced flow from d0 ends at the SEP itself (:func:`_returns`)."""
        d0 = np.ascontiguousarray(d0, dtype=float)
        key = d0.tobytes()
        if key not in self._memo:
            self._memo[key] = _returns(self.model, self.sep, d0)
        return self._memo[key]

    def left(self, x: np.ndarray) -> bool:
        """x's angles lie outside the basin. A test that fails to integrate answers "not
        left" here (not memoised): the exit point's scan meets it again and reports it."""
        try:
            return not self.returns(x[:self.model.N])
        except _BasinTestFailed:
            return False


def controlling_uep(sim: Simulator, sc: Scenario, E: EnergyFunction, fo: FaultOn, *,
                    tol: float = EXIT_TOL, span: float = 0.5,
                    basin: BasinTest | None = None, search: bool = True) -> ControllingUEP:
    """The UEP whose stable manifold the fault-on trajectory crosses (docs/method.md C14);
    a basin test that fails to integrate gives ``status=integration_failed``, no V_cr.
    ``basin``: the memoised basin test of ``sc.sep_post`` (shared with :func:`fault_on`).
    ``search=False``: the exit point only (all that ``pebs`` needs), no UEP (eq, V None)."""
    try:
        return _controlling_uep(sim, sc, E, fo, tol=tol, span=span,
                                basin=basin or BasinTest(sim.model, sc.sep_post),
                                search=search)
    except _BasinTestFailed as exc:
        return ControllingUEP(None, None, None, f"the reduced-flow basin test failed to "
                              f"integrate ({exc}): no exit point",
                              status=Status.integration_failed)


def _controlling_uep(sim: Simulator, sc: Scenario, E: EnergyFunction, fo: FaultOn, *,
                     tol: float, span: float, basin: BasinTest,
                     search: bool) -> ControllingUEP:
    """The steps of :func:`controlling_uep`:

    1. exit point: the first time the fault-on angles leave the basin of the SEP of the
       reduced angle flow (post-fault), found on the samples and refined by bisection;
    2. from the last point inside and the first point outside, the reduced flow runs close
       to the stable manifold of the controlling UEP: its point of minimum mismatch
       ||r(delta)|| (the minimum gradient point) is taken from each;
    3. Newton from those points; the first that converges to an equilibrium with at least
       one unstable mode is the controlling UEP.
    """
    model = sim.model
    N = model.N
    sep = sc.sep_post
    # coarse pass at the ends of fault_on's chunks (every COARSE samples: the tests its
    # ``until`` already made, memoised), then bisection on every FINE-th sample in between
    # and on the trajectory itself: about 11 new tests where a scan every 50 and then
    # every 5 samples took about 27 at 1.2 s of fault-on (ACTIVSg2000: 0.15 s a test)
    coarse = list(range(0, fo.t.size, COARSE)) + [fo.t.size - 1]
    prev = None
    for k in coarse:
        if not basin.returns(fo.x[k, :N]):
            break
        prev = k
    else:
        return ControllingUEP(None, None, None, "the fault-on trajectory never leaves the "
                              "basin of the reduced angle flow (no exit point)",
                              status=Status.no_exit_point)
    if prev is None:
        return ControllingUEP(None, None, 0.0, "the pre-fault state is outside the basin of "
                              "the post-fault reduced angle flow",
                              status=Status.no_exit_point)
    # bisection over every FINE-th sample between them (the bracket a scan every FINE
    # samples finds where the basin is left once in the chunk)
    grid = list(range(prev + FINE, k, FINE))
    lo, hi = -1, len(grid)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if basin.returns(fo.x[grid[mid], :N]):
            lo = mid
        else:
            hi = mid
    prev, k = (grid[lo] if lo >= 0 else prev), (grid[hi] if hi < len(grid) else k)
    # bisection on the fault-on trajectory between the samples prev (inside) and k (outside)
    ta, tb = fo.t[prev], fo.t[k]
    da, db = fo.x[prev, :N], fo.x[k, :N]
    while tb - ta > tol:
        tm = 0.5 * (ta + tb)
        dm = fo.state_at(sim, sc, tm)[:N]
        if basin.returns(dm):
            ta, da = tm, dm
        else:
            tb, db = tm, dm
    if not search:
        return ControllingUEP(None, None, float(ta), V_exit=E.V_delta(da))
    def the_sep(d):         # the SEP or a 2 pi copy of it: stable, type 0, not analysed
        return bool(np.max(np.abs(wrap(d[:N] - sep.delta))) < SAME_EQUILIBRIUM)

    for d0 in _starts(model, sep, db, da, span):
        eq = solve_equilibrium(model, d0, sep.iref, sep.p, sep.net,
                               w0=float(sep.x[N]) if model.coi else 0.0, unless=the_sep)
        if eq is not None and eq.type >= 1:
            x = np.concatenate([eq.delta, np.zeros(N)])
            return ControllingUEP(eq, E.V(x), float(ta), V_exit=E.V_delta(da))
    return ControllingUEP(None, None, float(ta), "Newton from the minimum gradient point "
                          "found no UEP", V_exit=E.V_delta(da), status=Status.no_candidate)


def _starts(model: Model, sep: Equilibrium, db: np.ndarray, da: np.ndarray, span: float):
    """Newton's starting points, in order: the minimum gradient point of the reduced flow
    from the first point outside (db), then from the last inside (da), then the exit
    points themselves (one-dimensional stable manifolds). Lazily: the flow from da is
    integrated only if Newton from db's minimum gradient point found no UEP (the same
    order and points as computing both first; on ACTIVSg2000 the CUEP's flows took 6.6 s
    of a 22.6 s energy analysis)."""
    for d0 in (db, da):
        D, rn = _flow(model, sep, d0, span)
        if D is not None:
            j = next((i for i in range(1, rn.size - 1)
                      if rn[i] <= rn[i - 1] and rn[i] < rn[i + 1]), int(np.argmin(rn)))
            yield D[:, j]
    yield db
    yield da


__all__ = ["BasinTest", "ControllingUEP", "controlling_uep", "angle_flow_end", "BASIN_SPAN",
           "BASIN_RADIUS", "EXIT_TOL", "FLOW_POINTS", "angle_flow_samples"]
