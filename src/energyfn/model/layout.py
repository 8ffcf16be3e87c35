"""The layout of the model's vectors: every block of the state, the parameters, the GFL
current references, the SEP unknowns and the integrators' parameter vector, by name.

One :class:`Layout` is built per model (``model.layout``); every module asks it for a slice
(``layout.state("delta")``, ``layout.param("gfm.D")``) instead of writing index arithmetic,
so adding a parameter block is one line here (:meth:`Layout.insert`), not a dozen edits.

* state ``x = [delta_L (n), delta_M (m), omega_L (n), omega_M (m)]`` (groups ``delta`` and
  ``omega``);
* parameters ``p = [gfl P, Q, KP, KI | gfm P, U, J, D | slack U]`` (Table I), then with
  current-limited GFMs their ``i_max`` (C20), with ride-through GFLs their ``i_max``,
  ``k_q``, ``v_th`` (C21), and last the mode flags (``gfm.limiting``, ``gfl.riding``;
  group ``mode``);
* GFL current references ``iref = [I_d (n), I_q (n)]`` (C3);
* SEP unknowns ``z = [delta (N), I_d (n), I_q (n)]``, and ``w_s`` with no infinite bus (C19);
  angle vectors ``[delta (N)]``, and ``w_s`` with none (the UEP search, the energy's
  reference, C23);
* the integrators' parameter vector ``[T, p, iref, net]`` (:meth:`Layout.pack`,
  :meth:`Layout.unpack`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..data.case import GFL_PARAMS as GFL_BLOCKS   # Table I, per GFL inverter
from ..data.case import GFM_PARAMS as GFM_BLOCKS   # Table I, per GFM inverter or machine
RIDE_THROUGH_BLOCKS = ("i_max", "k_q", "v_th")   # per ride-through GFL (C21)
MODE_FLAGS = ("limiting", "riding")          # the mode flags' attributes (C20, C21)

# the equations' names of the Table I blocks (paper notation), in p's order
EQUATION_NAMES = {"P_L": "gfl.P", "Q_L": "gfl.Q", "KP": "gfl.KP", "KI": "gfl.KI",
                  "P_M": "gfm.P", "U_M": "gfm.U", "J": "gfm.J", "D": "gfm.D",
                  "U_g": "slack.U"}


@dataclass(frozen=True)
class Block:
    """A named run of entries of one vector: ``kind`` (gfl, gfm, slack, or extra for an
    added block), the device indices of its entries and the attribute they hold."""

    name: str
    start: int
    kind: str
    attr: str
    devices: tuple[int, ...]
    default: float | None = None     # the value of an added block (None: from the case)

    @property
    def size(self) -> int:
        return len(self.devices)

    @property
    def slice(self) -> slice:
        return slice(self.start, self.start + self.size)

    @property
    def keys(self) -> tuple[str, ...]:
        """The name of each entry (``gfl2.KP``, ``slack.U``, ``dummy1``)."""
        if self.kind == "slack":
            return (f"slack.{self.attr}",)
        if self.kind == "extra":
            return tuple(f"{self.name}{k + 1}" for k in self.devices)
        return tuple(f"{self.kind}{k + 1}.{self.attr}" for k in self.devices)


def _blocks(specs) -> tuple[Block, ...]:
    out, k = [], 0
    for name, kind, attr, devices, default in specs:
        out.append(Block(name, k, kind, attr, tuple(devices), default))
        k += len(devices)
    return tuple(out)


def _span(blocks: tuple[Block, ...], names) -> slice:
    """The slice covering the adjacent blocks ``names`` (a group)."""
    bs = [b for b in blocks if b.name in names]
    if not bs:
        return slice(0, 0)
    s = slice(bs[0].start, bs[-1].start + bs[-1].size)
    if s.stop - s.start != sum(b.size for b in bs):
        raise ValueError(f"the blocks {names} are not adjacent")
    return s


def _lookup(blocks: tuple[Block, ...], groups: dict, name: str, what: str) -> slice:
    if name in groups:
        return _span(blocks, groups[name])
    for b in blocks:
        if b.name == name:
            return b.slice
    raise KeyError(f"no {what} block {name!r}")


@dataclass(frozen=True)
class Layout:
    """Every block of the model's vectors by name (module docstring)."""

    n: int
    m: int
    states: tuple[Block, ...]
    params: tuple[Block, ...]
    limited: tuple[int, ...] = ()
    ride_through: tuple[int, ...] = ()
    coi: bool = False

    @classmethod
    def build(cls, n: int, m: int, limited: tuple[int, ...] = (),
              ride_through: tuple[int, ...] = (), coi: bool = False) -> "Layout":
        L, M = range(n), range(m)
        states = _blocks([("delta_L", "gfl", "delta", L, None),
                          ("delta_M", "gfm", "delta", M, None),
                          ("omega_L", "gfl", "omega", L, None),
                          ("omega_M", "gfm", "omega", M, None)])
        specs = [(f"gfl.{a}", "gfl", a, L, None) for a in GFL_BLOCKS]
        specs += [(f"gfm.{a}", "gfm", a, M, None) for a in GFM_BLOCKS]
        specs += [("slack.U", "slack", "U", (0,), None),
                  ("gfm.i_max", "gfm", "i_max", limited, None)]
        specs += [(f"gfl.{a}", "gfl", a, ride_through, None) for a in RIDE_THROUGH_BLOCKS]
        specs += [("gfm.limiting", "gfm", "limiting", limited, 0.0),
                  ("gfl.riding", "gfl", "riding", ride_through, 0.0)]
        return cls(n, m, states, _blocks(specs), tuple(limited), tuple(ride_through), coi)

    def insert(self, name: str, size: int, after: str, default: float = 0.0) -> "Layout":
        """This layout with a parameter block ``name`` of ``size`` entries after the block
        ``after`` (every later block moves; the equations ask for their blocks by name)."""
        k = [b.name for b in self.params].index(after) + 1
        specs = [(b.name, b.kind, b.attr, b.devices, b.default) for b in self.params]
        specs.insert(k, (name, "extra", name, range(size), float(default)))
        return replace(self, params=_blocks(specs))

    # sizes ------------------------------------------------------------------------
    @property
    def N(self) -> int:
        return self.n + self.m

    @property
    def n_x(self) -> int:
        return 2 * self.N

    @property
    def n_p(self) -> int:
        return sum(b.size for b in self.params)

    @property
    def n_iref(self) -> int:
        return 2 * self.n

    @property
    def n_z(self) -> int:
        """SEP unknowns: angles, GFL currents, and w_s with no infinite bus (C19)."""
        return self.N + 2 * self.n + int(self.coi)

    @property
    def n_modes(self) -> int:
        return len(self.limited) + len(self.ride_through)

    # names ------------------------------------------------------------------------
    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(f"{b.name}{k + 1}" for b in self.states for k in b.devices)

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(key for b in self.params for key in b.keys)

    # slices -----------------------------------------------------------------------
    def state(self, name: str) -> slice:
        """Slice of x: ``delta_L``, ``delta_M``, ``omega_L``, ``omega_M``, or the groups
        ``delta`` (every angle) and ``omega`` (every frequency)."""
        groups = {"delta": ("delta_L", "delta_M"), "omega": ("omega_L", "omega_M")}
        return _lookup(self.states, groups, name, "state")

    def param(self, name: str) -> slice:
        """Slice of p: a block (``gfl.KP``, ``gfm.D``, ``slack.U``, ``gfm.i_max``,
        ``gfl.v_th``, ``gfm.limiting``, ...), an equation name of a Table I block
        (:data:`EQUATION_NAMES`: ``D``, ``U_g``), or the group ``mode`` (every flag)."""
        name = EQUATION_NAMES.get(name, name)
        groups = {"mode": ("gfm.limiting", "gfl.riding")}
        return _lookup(self.params, groups, name, "parameter")

    def iref(self, name: str) -> slice:
        """Slice of iref: ``I_d`` or ``I_q``."""
        return {"I_d": slice(0, self.n), "I_q": slice(self.n, 2 * self.n)}[name]

    def sep(self, name: str) -> slice:
        """Slice of the SEP unknowns z: ``delta``, ``iref`` (= [I_d, I_q]), ``I_d``,
        ``I_q``, ``w_s`` (empty with an infinite bus)."""
        N, n = self.N, self.n
        return {"delta": slice(0, N), "iref": slice(N, N + 2 * n), "I_d": slice(N, N + n),
                "I_q": slice(N + n, N + 2 * n),
                "w_s": slice(N + 2 * n, N + 2 * n + int(self.coi))}[name]

    def angle(self, name: str) -> slice:
        """Slice of an angle vector ``[delta (N), w_s]`` (the UEP search's unknowns, the
        energy's reference; w_s only with no infinite bus, C19, C23): ``delta_L``,
        ``delta_M``, ``delta``, ``w_s``."""
        if name == "w_s":
            return slice(self.N, self.N + int(self.coi))
        return self.state(name)

    @property
    def n_angle(self) -> int:
        return self.N + int(self.coi)

    def split(self, p) -> dict:
        """The Table I blocks of p by their equation names (P_L, ..., D, U_g)."""
        return {k: p[self.param(v)] for k, v in EQUATION_NAMES.items()}

    def with_param(self, p, name: str, value):
        """p with the block ``name`` set to ``value`` (NumPy: a copy; CasADi: an
        expression)."""
        s = self.param(name)
        if isinstance(p, (ca.MX, ca.SX)):
            parts = [p[:s.start], ca.DM(np.broadcast_to(np.asarray(value, float),
                                                        (s.stop - s.start,)).tolist()),
                     p[s.stop:]]
            return ca.vertcat(*[q for q in parts if q.numel()])
        q = np.array(p, dtype=float)
        q[s] = value
        return q

    def values(self, case) -> np.ndarray:
        """p of ``case``: its devices' values; mode flags 0 (C20, C21); an added block's
        default."""
        out = []
        for b in self.params:
            if b.default is not None:
                out += [b.default] * b.size
            elif b.kind == "slack":
                out.append(getattr(case.slack, b.attr))
            else:
                devs = case.gfl if b.kind == "gfl" else case.gfm
                out += [getattr(devs[k], b.attr) for k in b.devices]
        return np.array(out, dtype=float)

    # the integrators' parameter vector [T, p, iref, net] ----------------------------
    def n_packed(self, n_net: int) -> int:
        return 1 + self.n_p + self.n_iref + n_net

    def pack(self, T, p, iref, net):
        """``[T, p, iref, net]``, the parameter vector of every integrator (C3: iref fixed
        by the SEP; net the reduced network's, or the full network DAE's, vector); a
        CasADi expression when any part is symbolic."""
        if any(isinstance(v, (ca.MX, ca.SX)) for v in (T, p, iref, net)):
            return ca.vertcat(T, p, iref, net)
        return np.concatenate([[T], np.asarray(p, float), np.asarray(iref, float),
                               np.asarray(net, float)])

    def unpack(self, P) -> tuple:
        """(T, p, iref, net) of a packed vector (NumPy or CasADi)."""
        k1 = 1 + self.n_p
        k2 = k1 + self.n_iref
        return P[0], P[1:k1], P[k1:k2], P[k2:]
