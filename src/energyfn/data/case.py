"""The case and its parameters: frozen dataclasses in per unit on the case's system base.

:class:`NetworkData` holds a network as read (MATPOWER or PSS/E, by :mod:`energyfn.data.io`);
:class:`Case` adds the inverters, the slack, the variants and the faults. Parameter overrides
(variants, ``--set key=value``) return new cases; nothing is mutated. The readers that make a
case from files are in :mod:`energyfn.data.io` (``read_case`` in :mod:`energyfn.data.io.toml`);
this module imports none of them.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

import numpy as np

from ..errors import CaseError, ParameterError
from .faults import Fault, trip_label



# --------------------------------------------------------------------------------------
# data classes
# --------------------------------------------------------------------------------------
class TripError(ValueError):
    """A branch trip that names no in-service circuit, or not one of several (the caller
    turns it into its own error with the file or option it came from)."""


@dataclass(frozen=True)
class NetworkData:
    """MATPOWER bus/branch data in per unit on ``base_mva`` (as in the file)."""

    source: str
    base_mva: float
    bus: np.ndarray            # bus numbers (int)
    Pd: np.ndarray             # MW
    Qd: np.ndarray             # MVAr
    Gs: np.ndarray             # MW at V = 1
    Bs: np.ndarray             # MVAr at V = 1
    f_bus: np.ndarray          # branch from-bus numbers
    t_bus: np.ndarray
    r: np.ndarray
    x: np.ndarray
    b: np.ndarray
    tap: np.ndarray            # 0 in the file means 1
    shift_deg: np.ndarray
    status: np.ndarray         # 1 in service
    gen_bus: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    gen_Pg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gen_Qg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gen_Vg: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gen_mbase: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gen_status: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    bus_type: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    bus_Vm: np.ndarray = field(default_factory=lambda: np.zeros(0))     # stored solution
    bus_Va: np.ndarray = field(default_factory=lambda: np.zeros(0))     # degrees
    load_Vm: np.ndarray | None = None   # |V| at which loads are constant impedance (None: 1)
    # PSS/E data (None or empty for MATPOWER): branch shunts at the from/to end (G + jB,
    # p.u. on base_mva: line shunts GI+jBI, GJ+jBJ, transformer magnetising admittance)
    sh_f: np.ndarray | None = None
    sh_t: np.ndarray | None = None
    gen_id: tuple[str, ...] = ()       # machine id per generator (MATPOWER: "1", "2"... per bus)
    gen_xsource: np.ndarray | None = None   # ZSORCE X per generator (p.u. on MBASE), .raw only
    f_base: float | None = None        # the data's base frequency (Hz), .raw only
    revision: int = 0                  # PSS/E revision, .raw only
    notes: tuple[str, ...] = ()        # assumptions made reading the data
    ckt: tuple[str, ...] = ()          # circuit id per branch (PSS/E CKT; empty: numbered)

    def generator_id(self, k: int) -> str:
        """The id of generator k: the data's, or its rank among the generators of its bus."""
        if self.gen_id:
            return self.gen_id[k]
        return str(int(np.sum(self.gen_bus[:k + 1] == self.gen_bus[k])))

    def circuits(self) -> tuple[str, ...]:
        """The circuit id of every branch: PSS/E's CKT, or (MATPOWER) the branch's rank
        among the branches between the same two buses, in file order ("1", "2", ...)."""
        if self.ckt:
            return self.ckt
        seen: dict[tuple[int, int], int] = {}
        out = []
        for a, b in zip(self.f_bus.tolist(), self.t_bus.tolist()):
            key = (min(a, b), max(a, b))
            seen[key] = seen.get(key, 0) + 1
            out.append(str(seen[key]))
        return tuple(out)

    def trip_mask(self, a: int, b: int, circuit: str | None = None) -> np.ndarray:
        """The in-service branch between buses a and b that a trip of circuit ``circuit``
        takes out (a boolean mask over the branches). The one home of the rule: ``None``
        names the only in-service circuit there; raises :class:`TripError` if there is
        none, if ``circuit`` is not in service, or if several are and none is named."""
        pair = self.between(a, b) & self.in_service()
        ids = [c for c, hit in zip(self.circuits(), pair) if hit]
        if not ids:
            raise TripError(f"no in-service branch {a}-{b}")
        if circuit is None:
            if len(ids) > 1:
                raise TripError(f"{len(ids)} circuits of {a}-{b} are in service: name one "
                                f"({', '.join(trip_label(a, b, c) for c in ids)})")
            return pair
        if circuit not in ids:
            raise TripError(f"no in-service circuit {circuit!s} of {a}-{b} (in service: "
                            f"{', '.join(ids)})")
        return pair & (np.asarray(self.circuits()) == circuit)

    def parallel(self, a: int, b: int) -> int:
        """How many circuits between buses a and b are in service."""
        return int(np.sum(self.between(a, b) & self.in_service()))

    def in_service(self) -> np.ndarray:
        """The branches in service (a boolean mask): status > 0, the one home of the rule."""
        return self.status > 0

    def between(self, a: int, b: int) -> np.ndarray:
        """The branches joining buses a and b, either way round, in service or not (a
        boolean mask)."""
        return ((self.f_bus == a) & (self.t_bus == b)) | ((self.f_bus == b) & (self.t_bus == a))

    @property
    def n_bus(self) -> int:
        return int(self.bus.size)

    def index(self, bus: int) -> int:
        hits = np.flatnonzero(self.bus == bus)
        if hits.size == 0:
            raise KeyError(bus)
        return int(hits[0])


@dataclass(frozen=True)
class Base:
    S_base: float = 100.0
    f: float = 60.0
    omega_b: float = 2 * math.pi * 60.0


SLACK_KINDS = ("infinite_bus", "machine")


@dataclass(frozen=True)
class Slack:
    """The power-flow reference bus: an infinite bus (``U`` at angle 0, the paper's
    setting), or (``kind="machine"``) a bus whose generator is a classical machine like the
    others, so that the grid has no infinite bus (docs/method.md C19)."""

    bus: int
    U: float = 1.0
    kind: str = "infinite_bus"

    @property
    def infinite(self) -> bool:
        return self.kind == "infinite_bus"


@dataclass(frozen=True)
class GFL:
    """A grid-following inverter (PLL, fixed current references, C3); with a current limit
    i_max also fault ride-through: reactive current k_q I_n (v_th - |u|) injected below v_th,
    the references saturated at i_max with d- or q-priority (docs/method.md C21)."""

    name: str
    bus: int
    P: float
    Q: float
    KP: float
    KI: float
    i_max: float = math.inf     # current limit (p.u. on S_base; inf: no ride-through, C21)
    mbase: float = 0.0          # rating S_n (MVA) if given: the base of k_q and i_max_rated
    k_q: float = 2.0            # reactive current gain (p.u. of the rated current per p.u.
    #                             voltage below v_th; VDE-AR-N 4120's k = 2)
    v_th: float = 0.9           # ride-through threshold |u| (p.u.)
    priority: str = "q"         # which current keeps its reference at the limit: q or d

    @property
    def ride_through(self) -> bool:
        """A GFL with a current limit, hence fault ride-through (docs/method.md C21)."""
        return math.isfinite(self.i_max)

    def i_n(self, S_base: float) -> float:
        """The rated current (p.u. on S_base) that k_q is on: S_n / S_base, else 1 (no S_n:
        the device base is the system base, as in ANDES)."""
        return self.mbase / S_base if self.mbase else 1.0


@dataclass(frozen=True)
class GFM:
    """A grid-forming (VSG) inverter, or a classical machine on its internal bus
    (``kind="machine"``: J = 2H S_n/S_base, D on the system base, U = |E'|)."""

    name: str
    bus: int
    P: float
    U: float
    J: float
    D: float
    kind: str = "inverter"
    mbase: float = 0.0          # rating S_n (MVA): a machine's, actually used; an inverter's
    #                             if given (TOML S_n; then i_max_rated = i_max S_base / S_n)
    terminal: int = 0           # machines: the network bus behind x'_d (the generator's bus)
    xd_p: float = 0.0           # machines: x'_d (p.u. on S_n)
    mbase_data: float = 0.0     # machines: the data's MBASE (S_n is raised above a MATPOWER
    #                             mBase when the dispatch needs more: |S_g| / 0.9)
    machine_id: str = ""        # machines: the generator's id at its bus (PSS/E ID)
    D_source: str = ""          # machines: how D was obtained where not from the data
    #                             (the damper-winding estimate, docs/method.md C24)
    i_max: float = math.inf     # inverters: current limit (p.u. on S_base; inf: unlimited,
    #                             docs/method.md C20)
    limiting: str = "saturation"   # how i_max is kept: current saturation (C20) or a
    #                             virtual impedance (C22)
    vi_threshold: float = 0.9   # virtual impedance: acts above this fraction of i_max
    vi_xr: float = 5.0          # virtual impedance: its X/R ratio

    @property
    def limited(self) -> bool:
        """A GFM inverter with a finite current limit (docs/method.md C20)."""
        return self.kind == "inverter" and math.isfinite(self.i_max)


@dataclass(frozen=True)
class Variant:
    name: str
    description: str
    params: Mapping[str, Any]


@dataclass(frozen=True)
class Case:
    """A validated case. Use :meth:`variant` and :meth:`with_params` to derive others."""

    name: str
    description: str
    file: str
    network: NetworkData
    base: Base
    slack: Slack
    gfl: tuple[GFL, ...]
    gfm: tuple[GFM, ...]
    variants: Mapping[str, Variant]
    faults: Mapping[str, Fault]
    variant_name: str = "base"
    default_variant: str | None = None
    # angles [GFL..., GFM..., machines...] of the power-flow operating point (None: no power
    # flow); the SEP Newton starts there (the operating point, not another equilibrium)
    init_delta: tuple[float, ...] | None = None
    notes: tuple[str, ...] = ()     # assumptions made reading the data (PSS/E, machines)

    @property
    def n(self) -> int:
        return len(self.gfl)

    def require_infinite_bus(self, what: str, hint: str | None = None) -> None:
        """Refuse ``what`` on a case with no infinite bus: it is not built in centre-of-
        inertia coordinates (docs/method.md C19, C23); ``hint``: what works instead."""
        if not self.slack.infinite:
            raise ParameterError(
                f"{self.file}: this case has no infinite bus (slack kind = \"machine\"): "
                f"{what} is not built in centre-of-inertia coordinates (docs/method.md C23); "
                + (hint or "the transient energy function's verdicts (assess, cct, screen, "
                   "validate, vcr, ueps with --energy tef, the default) and simulation work"))

    @property
    def m(self) -> int:
        return len(self.gfm)

    def variant(self, name: str) -> "Case":
        if name not in self.variants:
            raise CaseError(f"unknown variant; known: "
                            f"{', '.join(sorted(self.variants)) or 'none'}",
                            file=self.file, field="variants", value=name)
        out = self.with_params(self.variants[name].params, _source=f"variants.{name}.params")
        return replace(out, variant_name=name)

    def with_params(self, params: Mapping[str, Any], _source: str = "params") -> "Case":
        """A copy with parameters overridden; keys like ``gfm.D`` (list) or ``gfl2.KI``."""
        gfl = [dict(g.__dict__) for g in self.gfl]
        gfm = [dict(g.__dict__) for g in self.gfm]
        slack = dict(self.slack.__dict__)
        for key, value in params.items():
            if key.strip().startswith("sg"):
                _apply_machine_param(key, value, gfm, self.base.S_base, self.file, _source)
            else:
                _apply_param(key, value, gfl, gfm, slack, self.file, _source,
                             self.base.S_base)
        new = replace(self, gfl=tuple(GFL(**g) for g in gfl), gfm=tuple(GFM(**g) for g in gfm),
                      slack=Slack(**slack))
        validate_devices(new)
        return new

    def param_values(self) -> dict[str, float]:
        """Every inverter-level parameter as ``{'gfl1.KP': ..., 'gfm2.D': ..., 'slack.U': ...}``."""
        out: dict[str, float] = {}
        for i, g in enumerate(self.gfl, 1):
            for a in GFL_PARAMS:
                out[f"gfl{i}.{a}"] = getattr(g, a)
        for i, g in enumerate(self.gfm, 1):
            for a in GFM_PARAMS:
                out[f"gfm{i}.{a}"] = getattr(g, a)
        out["slack.U"] = self.slack.U
        return out


GFL_PARAMS = ("P", "Q", "KP", "KI")
GFM_PARAMS = ("P", "U", "J", "D")
LIMIT_PARAMS = ("i_max", "i_max_rated")    # inverters (C20, C21): p.u. on S_base, or of
#                             the inverter's rated current S_n / S_base (needs S_n)
RIDE_THROUGH_PARAMS = ("k_q", "v_th")        # GFL ride-through (C21)
_KEY = re.compile(r"^(gfl|gfm|sg)(\d*)\.(\w+)$|^slack\.U$")
SG_PARAMS = ("H", "D")


def parse_param_key(key: str, n: int, m: int) -> list[tuple[str, int, str]]:
    """Expand a parameter key into ``(kind, index0, attribute)`` triples.

    ``gfm.D`` gives one triple per GFM in file order; ``gfm2.D`` one triple; ``slack.U``
    gives ``('slack', 0, 'U')``.
    """
    k = key.strip()
    mt = _KEY.match(k)
    if not mt:
        raise ParameterError(f"unknown parameter key {key!r}; expected gfl.P|Q|KP|KI|i_max|"
                             f"k_q|v_th, gfm.P|U|J|D|i_max (optionally numbered, e.g. "
                             f"gfm2.D) or slack.U")
    if k == "slack.U":
        return [("slack", 0, "U")]
    kind, num, attr = mt.group(1), mt.group(2), mt.group(3)
    allowed = GFL_PARAMS + LIMIT_PARAMS + RIDE_THROUGH_PARAMS if kind == "gfl" else \
        GFM_PARAMS + LIMIT_PARAMS
    if attr not in allowed:
        raise ParameterError(f"unknown attribute {attr!r} in {key!r}; {kind} has "
                             f"{', '.join(allowed)}")
    count = n if kind == "gfl" else m
    if num:
        i = int(num)
        if not 1 <= i <= count:
            raise ParameterError(f"{key!r}: there are {count} {kind.upper()} inverters")
        return [(kind, i - 1, attr)]
    return [(kind, i, attr) for i in range(count)]


def _apply_param(key, value, gfl, gfm, slack, file, source, S_base):
    try:
        targets = parse_param_key(key, len(gfl), len(gfm))
    except ParameterError as exc:
        raise CaseError(str(exc), file=file, field=source, value=key) from None
    if len(targets) > 1 and targets[0][0] == "gfm" and targets[0][2].startswith("i_max"):
        # gfm.i_max: over the GFM inverters only
        targets = [t for t in targets if gfm[t[1]]["kind"] == "inverter"]
    if isinstance(value, (list, tuple)):
        vals = list(value)
        if len(vals) != len(targets):
            raise CaseError(f"{key} expects {len(targets)} values", file=file,
                            field=f"{source}.{key}", value=value)
    else:
        vals = [value] * len(targets)
    for (kind, i, attr), v in zip(targets, vals):
        v = as_float(v, file, f"{source}.{key}")
        if kind == "slack":
            slack["U"] = v
        elif kind == "gfl" and attr == "i_max_rated":
            if not gfl[i]["mbase"] > 0:
                raise CaseError(f"{gfl[i]['name']} has no rating S_n (MVA) for i_max_rated; "
                                f"give S_n in its [[gfl]] table, or i_max on S_base",
                                file=file, field=f"{source}.{key}", value=v)
            gfl[i]["i_max"] = v * gfl[i]["mbase"] / S_base
        elif kind == "gfl" and attr in RIDE_THROUGH_PARAMS and not math.isfinite(gfl[i]["i_max"]):
            raise CaseError(f"{gfl[i]['name']} has no current limit, so no ride-through for "
                            f"{attr} to set: give gfl.i_max first (docs/method.md C21)",
                            file=file, field=f"{source}.{key}", value=v)
        elif kind == "gfl":
            gfl[i][attr] = v
        elif attr.startswith("i_max") and gfm[i]["kind"] == "machine":
            if len(targets) == 1:
                raise CaseError("a synchronous machine has no current limiter (i_max is for "
                                "GFM inverters)", file=file, field=f"{source}.{key}", value=v)
        elif attr == "i_max_rated":
            if not gfm[i]["mbase"] > 0:
                raise CaseError(f"{gfm[i]['name']} has no rating S_n (MVA) for i_max_rated; "
                                f"give S_n in its [[gfm]] table, or i_max on S_base",
                                file=file, field=f"{source}.{key}", value=v)
            gfm[i]["i_max"] = v * gfm[i]["mbase"] / S_base
        else:
            gfm[i][attr] = v


def _apply_machine_param(key, value, gfm, S_base, file, source):
    """``sg.H``, ``sg3.D`` (machine base, as in the case file) onto the machines' J and D."""
    mt = _KEY.match(key.strip())
    mach = [i for i, g in enumerate(gfm) if g["kind"] == "machine"]
    if not mt or mt.group(3) not in SG_PARAMS:
        raise CaseError(f"unknown machine parameter; sg has {', '.join(SG_PARAMS)}", file=file,
                        field=source, value=key)
    num, attr = mt.group(2), mt.group(3)
    if not mach:
        raise CaseError("the case has no synchronous machines", file=file, field=source,
                        value=key)
    if num:
        if not 1 <= int(num) <= len(mach):
            raise CaseError(f"there are {len(mach)} machines", file=file, field=source,
                            value=key)
        mach = [mach[int(num) - 1]]
    vals = list(value) if isinstance(value, (list, tuple)) else [value] * len(mach)
    if len(vals) != len(mach):
        raise CaseError(f"{key} expects {len(mach)} values", file=file,
                        field=f"{source}.{key}", value=value)
    for i, v in zip(mach, vals):
        v = as_float(v, file, f"{source}.{key}")
        g = gfm[i]
        if attr == "H":
            g["J"] = 2 * v * g["mbase"] / S_base
        else:
            g["D"] = v * g["mbase"] / S_base


_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def parse_number(text: str) -> float:
    """A plain decimal number (no underscores, no 'nan'/'inf', no hex): ValueError if not."""
    t = text.strip()
    if not _NUMBER.match(t):
        raise ValueError(text)
    return float(t)


def as_float(v, file, fieldname) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        if isinstance(v, str):
            try:
                v = parse_number(v)       # a string from --set; TOML numbers arrive as numbers
            except ValueError:
                raise CaseError("not a number", file=file, field=fieldname, value=v) from None
            if file and str(file).endswith(".toml"):
                raise CaseError("a number must not be quoted in TOML", file=file,
                                field=fieldname, value=v)
        else:
            raise CaseError("not a number", file=file, field=fieldname, value=v)
    v = float(v)
    if not math.isfinite(v):
        raise CaseError("not a finite number", file=file, field=fieldname, value=v)
    return v


LIMITING = ("saturation", "virtual_impedance")


def validate_devices(case: Case, *, machines_follow: bool = False) -> None:
    file = case.file
    known = set(case.network.bus.tolist())
    if case.slack.bus not in known:
        raise CaseError("unknown bus", file=file, field="slack.bus", value=case.slack.bus)
    if case.n + case.m < 1 and not machines_follow:
        raise CaseError("the case needs at least one GFL or GFM inverter (or machines)",
                        file=file, field="gfl/gfm")
    seen: dict[int, str] = {case.slack.bus: "slack"}
    names: dict[str, str] = {}
    for kind, devs in (("gfl", case.gfl), ("gfm", case.gfm)):
        for k, d in enumerate(devs):
            w = f"{kind}[{k}]"
            if d.name in names:         # results (peaks, limiter intervals) are keyed by name
                raise CaseError(f"name already used by {names[d.name]}", file=file,
                                field=f"{w}.name", value=d.name)
            names[d.name] = w
            if d.bus not in known:
                raise CaseError("unknown bus", file=file, field=f"{w}.bus", value=d.bus)
            if d.bus in seen:
                what = "the slack bus" if seen[d.bus] == "slack" else seen[d.bus]
                raise CaseError(f"bus already holds {what}", file=file, field=f"{w}.bus",
                                value=d.bus)
            seen[d.bus] = f"{kind}[{k}] ({d.name})"
    for k, g in enumerate(case.gfl):
        if g.KI <= 0:
            raise CaseError("PLL integral gain K_I must be positive", file=file,
                            field=f"gfl[{k}].KI", value=g.KI)
        if g.KP < 0:
            raise CaseError("PLL proportional gain K_P must be >= 0", file=file,
                            field=f"gfl[{k}].KP", value=g.KP)
        if not g.i_max > 0:
            raise CaseError("current limit i_max must be positive (p.u. on S_base)",
                            file=file, field=f"gfl[{k}].i_max", value=g.i_max)
        if not (math.isfinite(g.k_q) and g.k_q >= 0):
            raise CaseError("ride-through gain k_q must be >= 0", file=file,
                            field=f"gfl[{k}].k_q", value=g.k_q)
        if not 0 < g.v_th < 2:
            raise CaseError("ride-through threshold v_th must be in (0, 2) p.u.", file=file,
                            field=f"gfl[{k}].v_th", value=g.v_th)
        if g.priority not in ("d", "q"):
            raise CaseError("current priority must be 'd' or 'q'", file=file,
                            field=f"gfl[{k}].priority", value=g.priority)
    for k, g in enumerate(case.gfm):
        if g.J <= 0:
            raise CaseError("virtual inertia J must be positive", file=file,
                            field=f"gfm[{k}].J", value=g.J)
        if g.D < 0:
            raise CaseError("damping D must be >= 0", file=file, field=f"gfm[{k}].D", value=g.D)
        if g.U <= 0:
            raise CaseError("voltage reference U must be positive", file=file,
                            field=f"gfm[{k}].U", value=g.U)
        if not g.i_max > 0:
            raise CaseError("current limit i_max must be positive (p.u. on S_base)",
                            file=file, field=f"gfm[{k}].i_max", value=g.i_max)
        if g.limiting not in LIMITING:
            raise CaseError(f"limiting must be one of {', '.join(LIMITING)}", file=file,
                            field=f"gfm[{k}].limiting", value=g.limiting)
        if not 0 < g.vi_threshold < 1:
            raise CaseError("vi_threshold must be in (0, 1) (a fraction of i_max)", file=file,
                            field=f"gfm[{k}].vi_threshold", value=g.vi_threshold)
        if not g.vi_xr > 0:
            raise CaseError("vi_xr (X/R of the virtual impedance) must be positive",
                            file=file, field=f"gfm[{k}].vi_xr", value=g.vi_xr)
    kinds = {g.limiting for g in case.gfm if g.limited}
    if len(kinds) > 1:
        raise CaseError("every limited GFM of a case takes the same limiting (saturation or "
                        "virtual_impedance; docs/method.md C22)", file=file, field="gfm",
                        value=sorted(kinds))
    if case.slack.U < 0:
        raise CaseError("slack voltage must be >= 0", file=file, field="slack.U",
                        value=case.slack.U)
