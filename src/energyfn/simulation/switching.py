"""Integration with GFM current limiters and GFL ride-through (C20-C22): each mode with its
own equations, every switch located and restarted from. IDAS/CVODES zero-crossing events are
not used (broken in casadi 3.8.2): the mode is checked at the outputs, the crossing found by a
Hermite scan and Illinois steps that re-integrate exactly from the last good sample.

Works on a :class:`energyfn.simulation.simulate.Simulator` passed in (its single-mode ``integrate_mode``),
so it sits below the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..tolerances import LOCATE_CURRENT, LOCATE_TOL, SAME_INSTANT
from ..errors import NumericalError
from ..model.limits import (MODE_TOL, RELEASE_BAND, check_residual, mode_of, scales, with_mode,
                     wrong_side)

MAX_SWITCHES = 400          # limiter switches within one integrate call (else: chattering)
LIMIT_CHECK_STEP = 0.005    # s: with limiters, the mode is checked at least this often (more
#                             output points than asked for: two switches closer than this
#                             may be missed, the first of one found by the Hermite scan)


@dataclass
class LimiterTrace:
    """The limiters' state that one chain of segments carries from call to call (C20): the
    mode the last segment ended in, with the bytes of its end state (so that it is used only
    by a segment that continues from exactly there), and, when ``log`` is a list, every
    output's mode. Each chain (a run, a fault-on trajectory, a confirmation) passes its own
    trace; a Simulator holds none, so it is re-entrant."""

    last: tuple | None = None       # (end state bytes, limiter mode) of the last segment
    log: list | None = None         # when a list, every output's limiter mode is appended


def switched(sim, x0, T: float, p, iref, net, K: int, hint=None,
             trace: LimiterTrace | None = None):
    """:meth:`Simulator.integrate` with current limiters: the segment in the mode of its
    start (``hint``, or the mode ``trace``'s last segment ended in at x0, else found from
    the state),
    in blocks (:func:`_block`) checked at every output; at the first sample in the wrong
    mode the switch is located (:func:`_locate`), the mode flipped there and the rest
    integrated from it. Outputs: the grid refined to LIMIT_CHECK_STEP (it contains the K
    points asked for) and the switching instants."""
    m = sim.model
    K *= max(1, int(np.ceil(T / (K * LIMIT_CHECK_STEP))))   # checked every <= 5 ms
    grid = T * np.arange(1, K + 1) / K
    t, x = 0.0, np.asarray(x0, float)
    last = trace.last if trace is not None else None
    if hint is None and last is not None and last[0] == x.tobytes():
        hint = last[1]
    mode = mode_of(m, x, p, iref, net, hint)
    off = _offset(m, x, p, iref, net, mode)
    out_t, out_x, out_m, j, switches = [], [], [], 0, 0
    while j < K:
        pm = with_mode(m, p, mode)
        tt, xx = _block(sim, t, x, grid, j, pm, iref, net)
        v = _violation(m, xx, p, iref, net, mode, off)
        bad = np.flatnonzero(v > MODE_TOL)
        q = int(bad[0]) if bad.size else tt.size
        out_t.extend(tt[:q])
        out_x.extend(xx[:q])
        out_m.extend([mode] * q)
        if not bad.size:
            t, x = float(tt[-1]), xx[-1]
            j = int(np.searchsorted(grid, t + SAME_INSTANT))
            continue
        j = int(np.searchsorted(grid, float(tt[q - 1]) + SAME_INSTANT)) if q else j
        ta, xa = (float(tt[q - 1]), xx[q - 1]) if q > 0 else (t, x)
        t, x, flip = _locate(sim, ta, xa, float(tt[q]), xx[q], pm, p, iref, net, mode, off)
        mode = mode_of(m, x, p, iref, net, mode ^ flip)     # consistent after the switch
        off = _offset(m, x, p, iref, net, mode)
        switches += 1
        if switches > MAX_SWITCHES:
            raise NumericalError(f"more than {MAX_SWITCHES} current-limiter switches in "
                                 f"{T:g} s: the limiter chatters (docs/method.md C20-C22)")
        if t >= grid[j] - SAME_INSTANT:           # the switch falls on the grid point itself
            t = float(grid[j])
            j += 1
        out_t.append(t)
        out_x.append(x)
        out_m.append(mode)
    X = np.vstack(out_x)
    if m.limited:                   # the GFM limiters' fixed point, at every output kept
        check_residual(m, X, p, iref, net, np.array(out_m))
    if trace is not None:
        trace.last = (X[-1].tobytes(), out_m[-1])
        if trace.log is not None:
            trace.log.extend(out_m)
    return np.asarray(out_t), X


LIMIT_BLOCK = 20            # grid points per integrator call while a limiter acts: a wrong
#                             mode (singular where |r| -> 0) is integrated for at most this
#                             many check steps; with every limiter idle, the whole call


def _block(sim, t, x, grid, j, pm, iref, net):
    """From (t, x) up to LIMIT_BLOCK grid points from grid[j] on, in one mode; from a switch
    (t between grid points) to the next grid point only. An integration failure (a wrong
    mode can be singular: a limiter past its release, |r| -> 0) walks the same stretch in
    steps of 1/16 of the grid spacing instead, up to the first failing step, so the check
    finds where the mode went wrong."""
    h = grid[0]
    if j and abs(t - grid[j - 1]) > SAME_INSTANT or (j == 0 and t > 0):
        ends = grid[j:j + 1]
    else:
        idle = not np.any(pm[sim.model.sl_mode])    # the unlimited equations: never singular
        ends = grid[j:j + (grid.size - j if idle else min(LIMIT_BLOCK, grid.size - j))]
    try:
        return ends, sim.integrate_mode(x, ends[-1] - t, pm, iref, net, ends.size)[1]
    except NumericalError:
        steps = np.linspace(t, ends[-1], 16 * ends.size + 1)[1:]
        ts_, xs_, xc, tc = [], [], x, t
        for tn in steps:
            try:
                xc = sim.integrate_mode(xc, tn - tc, pm, iref, net, 1)[1][-1]
            except NumericalError:
                if not ts_:
                    raise
                break
            tc = tn
            ts_.append(tn)
            xs_.append(xc)
        return np.asarray(ts_), np.vstack(xs_)


def _violation(m, X, p, iref, net, mode, off) -> np.ndarray:
    """Per row, how far the state is past a switch out of ``mode`` (max over the limiters of
    :func:`wrong_side` less ``off``); > 0: the mode is wrong there."""
    return np.max(wrong_side(m, X, p, iref, net, mode) - off, axis=1)


def _offset(m, x, p, iref, net, mode) -> np.ndarray:
    """0, or where the piece starts on the switching surface but past it by more than
    MODE_TOL (a mode keeps a limiter within SURFACE_TOL: limits.modes_along), the amount
    it is past plus the release band: that limiter switches once it has moved a band on."""
    w = wrong_side(m, x, p, iref, net, mode)[0]
    return np.where(w > MODE_TOL, w + RELEASE_BAND * scales(m, p), 0.0)


def _locate(sim, ta, xa, tb, xb, pm, p, iref, net, mode, off):
    """The switching instant in (ta, tb]: (t*, x(t*), components that switch). A first guess
    from the cubic Hermite interpolant of the two samples (64 points), then Illinois steps,
    each integrating exactly from the good sample xa."""
    m = sim.model

    def at(t):
        x = sim.integrate_mode(xa, t - ta, pm, iref, net, 1)[1][-1] if t > ta else xa
        return x, float(_violation(m, x, p, iref, net, mode, off)[0])

    lo, hi, vlo = ta, tb, float(_violation(m, xa, p, iref, net, mode, off)[0])
    xhi, vhi = xb, float(_violation(m, xb, p, iref, net, mode, off)[0])
    guess = _hermite_guess(m, ta, xa, tb, xb, pm, p, iref, net, mode, off)
    if guess is not None and lo < guess < hi:
        xm, vm = at(guess)
        if vm > MODE_TOL * 1e-3:
            hi, xhi, vhi = guess, xm, vm
        else:
            lo, vlo = guess, vm
    side = 0
    for _ in range(200):
        if hi - lo <= LOCATE_TOL or abs(vhi) <= LOCATE_CURRENT:
            break
        tm = hi - vhi * (hi - lo) / (vhi - vlo) if vhi != vlo else 0.5 * (lo + hi)
        tm = min(max(tm, lo + 0.01 * (hi - lo)), hi - 0.01 * (hi - lo))
        xm, vm = at(tm)
        if vm > MODE_TOL * 1e-3:
            hi, xhi, vhi = tm, xm, vm
            vlo = vlo * 0.5 if side == -1 else vlo
            side = -1
        else:
            lo, vlo = tm, vm
            vhi = vhi * 0.5 if side == 1 else vhi
            side = 1
    flip = wrong_side(m, xhi, p, iref, net, mode)[0] - off > -LOCATE_CURRENT
    return hi, xhi, flip


def _hermite_guess(m, ta, xa, tb, xb, pm, p, iref, net, mode, off) -> float | None:
    """Where the cubic Hermite interpolant of (xa, f(xa)), (xb, f(xb)) first crosses the
    switching surface (linear between 64 points), or None."""
    h = tb - ta
    fa, fb = (np.asarray(m.f(x, pm, iref, net)).ravel() * h for x in (xa, xb))
    s = np.linspace(0.0, 1.0, 65)[:, None]
    X = ((2 * s**3 - 3 * s**2 + 1) * xa + (s**3 - 2 * s**2 + s) * fa
         + (-2 * s**3 + 3 * s**2) * xb + (s**3 - s**2) * fb)
    v = _violation(m, X, p, iref, net, mode, off)
    k = np.flatnonzero(v > 0)
    if not k.size or k[0] == 0:
        return None
    k = int(k[0])
    w = v[k - 1] / (v[k - 1] - v[k])
    return float(ta + h * (s[k - 1, 0] + w * (s[k, 0] - s[k - 1, 0])))


__all__ = ["LimiterTrace", "switched"]
