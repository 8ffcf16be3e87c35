"""Case files: a TOML description of inverters, slack and faults over a MATPOWER network.

``read_case(path_or_name)`` reads and validates everything into frozen dataclasses in per
unit on the case's system base. Parameter overrides (variants, ``--set key=value``) return
new cases; nothing is mutated. The file format is documented in ``docs/case-format.md``.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Callable, Any, Mapping

import numpy as np

from ..errors import CaseError, ParameterError, read_data_file
from .faults import BusFault, Fault, LineOutage, SlackVoltageSag, trip_label

BUNDLED_CASES = ("ieee14_mixed", "ieee9_mixed", "ieee39_inverters", "ieee39_mixed", "ieee118_mixed",
                 "activsg2000_mixed")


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
        _validate_devices(new)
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
        v = _as_float(v, file, f"{source}.{key}")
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
        v = _as_float(v, file, f"{source}.{key}")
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


def _as_float(v, file, fieldname) -> float:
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


# --------------------------------------------------------------------------------------
# MATPOWER
# --------------------------------------------------------------------------------------
def read_matpower(path: str | Path) -> NetworkData:
    """Read a MATPOWER ``.m`` case with ``matpowercaseframes`` and check it."""
    p = Path(path)
    src = str(p)
    head = read_data_file(p, "MATPOWER file")
    if "mpc.bus" not in head or "mpc.branch" not in head:
        raise CaseError("not a MATPOWER case file (no 'mpc.bus' and 'mpc.branch' matrices)",
                        file=src)
    for part, need in (("bus", 13), ("gen", 10), ("branch", 11)):
        _check_rows(head, part, need, src)
    try:
        import warnings

        from matpowercaseframes import CaseFrames

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")      # pandas deprecation noise inside the reader
            cf = CaseFrames(str(p))
        for part in ("baseMVA", "bus", "branch"):
            if getattr(cf, part, None) is None:
                raise CaseError(f"the mpc.{part} data are missing or cut off", file=src,
                                field=f"mpc.{part}")
        base = float(cf.baseMVA)
        bus = np.asarray(cf.bus.values, dtype=float)
        branch = np.asarray(cf.branch.values, dtype=float)
        gen = np.asarray(cf.gen.values, dtype=float) if getattr(cf, "gen", None) is not None \
            else np.zeros((0, 10))
    except CaseError:
        raise
    except AttributeError:      # the reader's way of saying a matrix never ended
        raise CaseError("the MATPOWER data are incomplete: a matrix (mpc.bus, mpc.gen or "
                        "mpc.branch) is missing or cut off", file=src) from None
    except Exception as exc:  # the reader raises many kinds on malformed text
        raise CaseError(f"cannot parse MATPOWER data: {type(exc).__name__}: {exc}",
                        file=src) from None
    nums = _check_matpower(src, base, bus, branch, gen)
    return NetworkData(
        source=src, base_mva=base, bus=nums,
        Pd=bus[:, 2].copy(), Qd=bus[:, 3].copy(), Gs=bus[:, 4].copy(), Bs=bus[:, 5].copy(),
        f_bus=branch[:, 0].astype(int), t_bus=branch[:, 1].astype(int),
        r=branch[:, 2].copy(), x=branch[:, 3].copy(), b=branch[:, 4].copy(),
        tap=branch[:, 8].copy(), shift_deg=branch[:, 9].copy(), status=branch[:, 10].astype(int),
        gen_bus=gen[:, 0].astype(int) if gen.size else np.zeros(0, dtype=int),
        gen_Pg=gen[:, 1].copy() if gen.size else np.zeros(0),
        gen_Qg=gen[:, 2].copy() if gen.size else np.zeros(0),
        gen_Vg=gen[:, 5].copy() if gen.size else np.zeros(0),
        gen_mbase=gen[:, 6].copy() if gen.size else np.zeros(0),
        gen_status=gen[:, 7].astype(int) if gen.size else np.zeros(0, dtype=int),
        bus_type=bus[:, 1].astype(int), bus_Vm=bus[:, 7].copy(), bus_Va=bus[:, 8].copy(),
    )


def _check_matpower(src: str, base: float, bus, branch, gen):
    """The MATPOWER matrices checked (shapes, finite numbers, bus numbers and types, branch
    ends and impedances, magnitudes); returns the bus numbers as integers."""
    if bus.ndim != 2 or bus.shape[1] < 13:
        raise CaseError("bus matrix must have at least 13 columns", file=src, field="mpc.bus",
                        value=bus.shape)
    if branch.ndim != 2 or branch.shape[1] < 11:
        raise CaseError("branch matrix must have at least 11 columns", file=src,
                        field="mpc.branch", value=branch.shape)
    if not np.all(np.isfinite(bus[:, :13])) or not np.all(np.isfinite(branch[:, :11])):
        raise CaseError("non-finite number in bus or branch data", file=src)
    if not (base > 0 and math.isfinite(base)):
        raise CaseError("baseMVA must be positive", file=src, field="mpc.baseMVA", value=base)
    nums = bus[:, 0]
    if np.any(nums != np.round(nums)):
        raise CaseError("bus numbers must be integers", file=src, field="mpc.bus", value=nums)
    nums = nums.astype(int)
    uniq, counts = np.unique(nums, return_counts=True)
    if np.any(counts > 1):
        raise CaseError("duplicate bus number", file=src, field="mpc.bus",
                        value=int(uniq[counts > 1][0]))
    bad_type = [int(b) for b, t in zip(nums, bus[:, 1]) if t not in (1, 2, 3, 4)]
    if bad_type:
        raise CaseError("bus type must be 1 (PQ), 2 (PV), 3 (slack) or 4 (isolated)",
                        file=src, field=f"mpc.bus[{bad_type[0]}].BUS_TYPE",
                        value=int(bus[list(nums).index(bad_type[0]), 1]))
    known = set(nums.tolist())
    for col, name in ((0, "F_BUS"), (1, "T_BUS")):
        for k, b in enumerate(branch[:, col].astype(int)):
            if b not in known:
                raise CaseError(f"branch {k + 1} refers to unknown bus", file=src,
                                field=f"mpc.branch.{name}", value=int(b))
    z = branch[:, 2] + 1j * branch[:, 3]
    on = branch[:, 10] > 0
    # a negative x is real data (series compensation, star points of 3-winding
    # transformers: case300 has one); a negative r is not
    if np.any((branch[:, 2] < 0) & on):
        k = int(np.flatnonzero((branch[:, 2] < 0) & on)[0])
        raise CaseError(f"branch {k + 1} has a negative resistance", file=src,
                        field=f"mpc.branch[{k + 1}].BR_R", value=float(branch[k, 2]))
    if np.any((np.abs(z) == 0) & on):
        k = int(np.flatnonzero((np.abs(z) == 0) & on)[0])
        raise CaseError(f"branch {k + 1} ({int(branch[k, 0])}-{int(branch[k, 1])}) has zero "
                        f"impedance", file=src, field=f"mpc.branch[{k + 1}].BR_X")
    from .psse import check_magnitudes

    check_magnitudes(src, base, nums, {"PD": bus[:, 2], "QD": bus[:, 3], "GS": bus[:, 4],
                                       "BS": bus[:, 5]}, "mpc.bus[{b}].{f}")
    if gen.size:
        check_magnitudes(src, base, gen[:, 0].astype(int), {"PG": gen[:, 1], "QG": gen[:, 2]},
                         "mpc.gen at bus {b}, {f}")
    return nums


def _matrix_rows(text: str, part: str) -> list[tuple[int, int]]:
    """(line number, column count) of each row of ``mpc.<part> = [ ... ];`` in MATPOWER
    text (rows end at ';' or a line end, '%' starts a comment); empty if the matrix is
    absent or never closed (the reader then says the data are incomplete)."""
    m = re.search(rf"mpc\.{part}\s*=\s*\[", text)
    if m is None:
        return []
    no, rows = text.count("\n", 0, m.end()) + 1, []
    for line in text[m.end():].splitlines():
        code = line.split("%", 1)[0]
        for row in code.split("]", 1)[0].split(";"):
            cols = row.replace(",", " ").split()
            if cols:
                rows.append((no, len(cols)))
        if "]" in code:
            return rows
        no += 1
    return []


def _check_rows(text: str, part: str, need: int, src: str) -> None:
    """Each row of mpc.<part> has at least ``need`` columns (a short row made the reader's
    numpy array ragged: 'inhomogeneous shape')."""
    for k, (no, n) in enumerate(_matrix_rows(text, part), 1):
        if n < need:
            raise CaseError(f"{part} row {k} (line {no}) has {n} columns, expected at least "
                            f"{need}", file=src, field=f"mpc.{part}")


def read_network(path: str | Path) -> NetworkData:
    """A network file by its suffix: PSS/E ``.raw`` or MATPOWER ``.m``."""
    if Path(path).suffix.lower() == ".raw":
        from .psse import read_raw

        return NetworkData(**read_raw(path))
    return read_matpower(path)


# --------------------------------------------------------------------------------------
# TOML
# --------------------------------------------------------------------------------------
def bundled_dir() -> Path:
    """Directory of the bundled case files (package data, or the repo's models/)."""
    try:
        d = Path(str(resources.files("energyfn") / "models"))
        if d.is_dir():
            return d
    except (ModuleNotFoundError, TypeError):
        pass
    return Path(__file__).resolve().parents[3] / "models"


def resolve_case_path(path_or_name: str | Path) -> Path:
    p = Path(path_or_name)
    if p.is_file():
        return p
    name = str(path_or_name)
    if name in BUNDLED_CASES or (p.suffix == "" and (bundled_dir() / f"{name}.toml").is_file()):
        return bundled_dir() / f"{name}.toml"
    raise CaseError(f"no such case file, and not a bundled case name (bundled: "
                    f"{', '.join(BUNDLED_CASES)})", file=str(path_or_name))


def generator_dispatch(net: NetworkData, bus: int) -> tuple[float, float, float, bool]:
    """(P, Q, |V| set-point, has a generator) of the in-service generators at ``bus``, P and
    Q in p.u. of the file's baseMVA (0, 0, 1 where there is none)."""
    on = (net.gen_bus == bus) & (net.gen_status > 0)
    P = float(net.gen_Pg[on].sum()) / net.base_mva
    Q = float(net.gen_Qg[on].sum()) / net.base_mva
    return P, Q, float(net.gen_Vg[on][0]) if on.any() else 1.0, bool(on.any())


def inverter_tables(net: NetworkData, gfm=(), gfl=(), named_by_bus: bool = False
                    ) -> tuple[list[dict], list[dict]]:
    """[[gfl]] and [[gfm]] tables for inverters replacing the generators at these buses: P,
    Q, U from the dispatch, the paper's PLL gains, VSG J = 1 s and D = 3 per p.u. of P (at
    least 0.1). Used by the ``[replace]`` table and ``energyfn case new``."""
    out_l, out_m = [], []
    for k, b in enumerate(gfl):
        P, Q, _, _ = generator_dispatch(net, b)
        out_l.append({"name": f"GFL@{b}" if named_by_bus else f"GFL{k + 1}", "bus": int(b), "P": P, "Q": Q, "KP": 0.2,
                      "KI": 20.0})
    for k, b in enumerate(gfm):
        P, _, V, _ = generator_dispatch(net, b)
        sc = max(abs(P), 0.1)
        out_m.append({"name": f"GFM@{b}" if named_by_bus else f"GFM{k + 1}", "bus": int(b),
                      "P": P, "U": V, "J": sc,
                      "D": 3 * sc})
    return out_l, out_m


def _replace_tables(rep, net, slack_bus: int, file: str) -> tuple[list[dict], list[dict]]:
    """The ``[replace]`` table: ``gfm = [30, 31]``, ``gfl = [32, 33]`` put inverters in
    place of the generators at those buses (the rest stay machines with ``[machines]``)."""
    if rep is None:
        return [], []
    if not isinstance(rep, dict) or set(rep) - {"gfm", "gfl"}:
        raise CaseError("must be a table with lists 'gfm' and 'gfl' of bus numbers",
                        file=file, field="replace", value=rep)
    lists = {}
    for kind in ("gfm", "gfl"):
        v = rep.get(kind, [])
        if not isinstance(v, list) or not all(isinstance(b, int) for b in v):
            raise CaseError("must be a list of bus numbers", file=file,
                            field=f"replace.{kind}", value=v)
        for b in v:
            if not generator_dispatch(net, b)[3]:
                raise CaseError("no in-service generator at this bus to replace", file=file,
                                field=f"replace.{kind}", value=b)
            if b == slack_bus:
                raise CaseError("the slack bus cannot hold an inverter", file=file,
                                field=f"replace.{kind}", value=b)
        lists[kind] = v
    both = sorted(set(lists["gfm"]) & set(lists["gfl"]))
    if both:
        raise CaseError("a bus cannot hold a GFM and a GFL", file=file, field="replace",
                        value=both)
    return inverter_tables(net, lists["gfm"], lists["gfl"], named_by_bus=True)


def read_case(path_or_name: str | Path, variant: str | None = None, *,
              machines: Callable[[Case, dict], Case] | None = None) -> Case:
    """Read and validate a TOML case (path, or a bundled name such as ``ieee14_mixed``).

    Without ``variant`` the file's ``default_variant`` (if any) is *not* applied: the
    parameters are those written in the device tables. A ``[machines]`` table is handed to
    ``machines(case, spec)`` (the power flow lives above this module:
    :func:`energyfn.grid.load_case` passes it), so parsing never imports upward.
    """
    path = resolve_case_path(path_or_name)
    file = str(path)
    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"malformed TOML: {exc}", file=file) from None
    except OSError as exc:
        raise CaseError(f"cannot read: {exc}", file=file) from None

    check_keys(doc, TOP_KEYS, file, "")
    meta = _table(doc, "case", file)
    check_keys(meta, CASE_KEYS, file, "case")
    net_path = path.parent / _network_file(doc, meta, file)
    network = read_network(net_path)

    base_t = doc.get("base", {})
    if not isinstance(base_t, dict):
        raise CaseError("must be a table", file=file, field="base", value=base_t)
    check_keys(base_t, BASE_KEYS, file, "base")
    S_base = _as_float(base_t.get("S_base", network.base_mva), file, "base.S_base")
    f = _as_float(base_t.get("f", 60.0), file, "base.f")
    if S_base <= 0:
        raise CaseError("must be positive", file=file, field="base.S_base", value=S_base)
    if f <= 0:
        raise CaseError("must be positive", file=file, field="base.f", value=f)
    omega_b = _as_float(base_t.get("omega_b", 2 * math.pi * f), file, "base.omega_b")
    if omega_b <= 0:
        raise CaseError("must be positive", file=file, field="base.omega_b", value=omega_b)
    base = Base(S_base=S_base, f=f, omega_b=omega_b)

    sl = _table(doc, "slack", file)
    check_keys(sl, SLACK_KEYS, file, "slack")
    kind = sl.get("kind", "infinite_bus")
    if kind not in SLACK_KINDS:
        raise CaseError(f"must be one of {', '.join(SLACK_KINDS)}", file=file,
                        field="slack.kind", value=kind)
    slack = Slack(bus=_get_int(sl, "bus", file, "slack.bus"),
                  U=_as_float(sl.get("U", 1.0), file, "slack.U"), kind=kind)
    if kind == "machine" and "machines" not in doc:
        raise CaseError("a machine slack needs the [machines] table (its generator becomes "
                        "a classical machine)", file=file, field="slack.kind", value=kind)

    rep_gfl, rep_gfm = _replace_tables(doc.get("replace"), network, slack.bus, file)
    gfl_t = _array(doc, "gfl", file) + rep_gfl
    gfm_t = _array(doc, "gfm", file) + rep_gfm
    gfl = tuple(_read_gfl(t, k, file, S_base) for k, t in enumerate(gfl_t))
    gfm = tuple(_read_gfm(t, k, file, S_base) for k, t in enumerate(gfm_t))

    variants = {}
    for vname, vt in (doc.get("variants") or {}).items():
        if not isinstance(vt, dict):
            raise CaseError("must be a table", file=file, field=f"variants.{vname}", value=vt)
        check_keys(vt, VARIANT_KEYS, file, f"variants.{vname}")
        params = vt.get("params", {})
        if not isinstance(params, dict):
            raise CaseError("must be a table", file=file, field=f"variants.{vname}.params",
                            value=params)
        variants[vname] = Variant(vname, str(vt.get("description", "")), dict(params))

    faults = {}
    for fname, ft in (doc.get("faults") or {}).items():
        faults[fname] = _read_fault(fname, ft, file, network)
        if isinstance(faults[fname], SlackVoltageSag) and not slack.infinite:
            raise CaseError("a slack-voltage sag needs an infinite bus; this case's slack is a "
                            "machine (use a bus fault)", file=file, field=f"faults.{fname}.type",
                            value="slack_voltage")

    case = Case(name=str(meta.get("name", path.stem)), description=str(meta.get("description", "")),
                file=file, network=network, base=base, slack=slack, gfl=gfl, gfm=gfm,
                variants=variants, faults=faults,
                default_variant=meta.get("default_variant"), notes=network.notes)
    _validate_devices(case, machines_follow="machines" in doc)
    if "machines" in doc:
        spec = doc["machines"]
        if not isinstance(spec, dict):
            raise CaseError("must be a table", file=file, field="machines", value=spec)
        if machines is None:
            raise CaseError("a [machines] table needs the power flow: load the case with "
                            "energyfn.load_case", file=file, field="machines")
        case = machines(case, spec)
    for vname in variants:  # check every variant applies cleanly now, not at first use
        case.variant(vname)
    if case.default_variant is not None and case.default_variant not in variants:
        raise CaseError("default_variant is not a defined variant", file=file,
                        field="case.default_variant", value=case.default_variant)
    if variant is not None:
        case = case.variant(variant)
    return case


TOP_KEYS = ("case", "base", "slack", "gfl", "gfm", "replace", "variants", "faults",
            "machines", "network")
NETWORK_KEYS = ("file",)


def _network_file(doc: dict, meta: dict, file: str) -> str:
    """The network file: ``[case] network = "…"`` or ``[network] file = "…"`` (one of them;
    a MATPOWER .m or PSS/E .raw, relative to the case file)."""
    if "network" in doc:
        t = _table(doc, "network", file)
        check_keys(t, NETWORK_KEYS, file, "network")
        if "network" in meta:
            raise CaseError("give the network once: [case] network or [network] file",
                            file=file, field="network.file", value=t.get("file"))
        return _get(t, "file", str, file, "network.file")
    return _get(meta, "network", str, file, "case.network")
CASE_KEYS = ("name", "description", "network", "default_variant")
BASE_KEYS = ("S_base", "f", "omega_b")
SLACK_KEYS = ("bus", "U", "kind")
GFL_KEYS = ("name", "bus", "P", "Q", "KP", "KI", "i_max", "i_max_rated", "S_n", "k_q", "v_th",
            "priority")
GFM_KEYS = ("name", "bus", "P", "U", "J", "D", "kp", "wc", "i_max", "i_max_rated", "S_n",
            "limiting", "vi_threshold", "vi_xr")
LIMITING = ("saturation", "virtual_impedance")
VARIANT_KEYS = ("description", "params")
FAULT_KEYS = {"slack_voltage": ("type", "description", "U_fault"),
              "bus": ("type", "description", "bus", "z_f", "trip"),
              "line_outage": ("type", "description", "from_bus", "to_bus", "circuit")}
MACHINE_KEYS = ("H", "D", "xd_p", "dyr", "override", "loads")
MACHINE_OVERRIDE_KEYS = ("bus", "id", "H", "D", "xd_p")


def check_keys(t: dict, allowed, file: str, where: str) -> None:
    """Refuse a key the table does not define (a typo must not be ignored), naming the
    closest valid one."""
    import difflib

    for key in t:
        if key not in allowed:
            near = difflib.get_close_matches(str(key), list(allowed), n=1, cutoff=0.5)
            hint = f"; did you mean {near[0]!r}?" if near else f"; valid: {', '.join(allowed)}"
            raise CaseError(f"unknown key{hint}", file=file,
                            field=f"{where}.{key}" if where else str(key), value=t[key])


def _table(doc, name, file) -> dict:
    t = doc.get(name)
    if t is None:
        raise CaseError("missing table", file=file, field=name)
    if not isinstance(t, dict):
        raise CaseError("must be a table", file=file, field=name, value=t)
    return t


def _array(doc, name, file) -> list:
    t = doc.get(name, [])
    if not isinstance(t, list) or not all(isinstance(x, dict) for x in t):
        raise CaseError("must be an array of tables ([[%s]])" % name, file=file, field=name)
    return t


def _get(t, key, typ, file, fieldname):
    if key not in t:
        raise CaseError("missing field", file=file, field=fieldname)
    v = t[key]
    if not isinstance(v, typ):
        raise CaseError(f"must be {typ.__name__}", file=file, field=fieldname, value=v)
    return v


def _get_int(t, key, file, fieldname) -> int:
    if key not in t:
        raise CaseError("missing field", file=file, field=fieldname)
    v = t[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise CaseError("must be an integer bus number", file=file, field=fieldname, value=v)
    return int(v)


def _num(t, key, file, fieldname, default=None) -> float:
    if key not in t:
        if default is None:
            raise CaseError("missing field", file=file, field=fieldname)
        return default
    return _as_float(t[key], file, fieldname)


def _rating_and_limit(t, w, file, S_base: float) -> tuple[float, float]:
    """An inverter's rating S_n (MVA, 0 if absent) and current limit i_max (p.u. on S_base,
    inf if absent) from ``i_max`` or ``i_max_rated`` (p.u. of S_n / S_base)."""
    S_n = _num(t, "S_n", file, f"{w}.S_n") if "S_n" in t else 0.0
    if "S_n" in t and not S_n > 0:
        raise CaseError("inverter rating S_n must be positive (MVA)", file=file,
                        field=f"{w}.S_n", value=S_n)
    i_max = _num(t, "i_max", file, f"{w}.i_max") if "i_max" in t else math.inf
    if "i_max_rated" in t:
        if "i_max" in t:
            raise CaseError("give i_max (p.u. on S_base) or i_max_rated (p.u. of the rated "
                            "current), not both", file=file, field=w)
        if not S_n:
            raise CaseError("i_max_rated needs the inverter's rating S_n (MVA)", file=file,
                            field=f"{w}.i_max_rated")
        i_max = _num(t, "i_max_rated", file, f"{w}.i_max_rated") * S_n / S_base
    return S_n, i_max


def _read_gfl(t, k, file, S_base: float) -> GFL:
    w = f"gfl[{k}]"
    check_keys(t, GFL_KEYS, file, w)
    S_n, i_max = _rating_and_limit(t, w, file, S_base)
    rt = {}
    for key in ("k_q", "v_th", "priority"):
        if key in t and not math.isfinite(i_max):
            raise CaseError("a ride-through setting needs the GFL's current limit (i_max or "
                            "i_max_rated, docs/method.md C21)", file=file, field=f"{w}.{key}",
                            value=t[key])
    if "k_q" in t:
        rt["k_q"] = _num(t, "k_q", file, f"{w}.k_q")
    if "v_th" in t:
        rt["v_th"] = _num(t, "v_th", file, f"{w}.v_th")
    if "priority" in t:
        rt["priority"] = _get(t, "priority", str, file, f"{w}.priority")
    return GFL(name=str(t.get("name", f"GFL{k + 1}")), bus=_get_int(t, "bus", file, f"{w}.bus"),
               P=_num(t, "P", file, f"{w}.P"), Q=_num(t, "Q", file, f"{w}.Q"),
               KP=_num(t, "KP", file, f"{w}.KP"), KI=_num(t, "KI", file, f"{w}.KI"),
               i_max=i_max, mbase=S_n, **rt)


def _read_gfm(t, k, file, S_base: float) -> GFM:
    w = f"gfm[{k}]"
    check_keys(t, GFM_KEYS, file, w)
    has_vsg = "J" in t or "D" in t
    has_droop = "kp" in t or "wc" in t
    if has_vsg and has_droop:
        raise CaseError("give either J, D (VSG) or kp, wc (droop), not both", file=file, field=w)
    if has_droop:
        kp = _num(t, "kp", file, f"{w}.kp")
        wc = _num(t, "wc", file, f"{w}.wc")
        if kp <= 0:
            raise CaseError("droop gain must be positive", file=file, field=f"{w}.kp", value=kp)
        if wc <= 0:
            raise CaseError("filter cut-off must be positive", file=file, field=f"{w}.wc",
                            value=wc)
        J, D = 1.0 / (kp * wc), 1.0 / kp     # 1/J = kp*wc, D/J = wc (paper Sec. II)
    else:
        J, D = _num(t, "J", file, f"{w}.J"), _num(t, "D", file, f"{w}.D")
    S_n, i_max = _rating_and_limit(t, w, file, S_base)
    lim = {}
    for key in ("limiting", "vi_threshold", "vi_xr"):
        if key in t and not math.isfinite(i_max):
            raise CaseError("a current-limiter setting needs the GFM's current limit (i_max or "
                            "i_max_rated, docs/method.md C20, C22)", file=file,
                            field=f"{w}.{key}", value=t[key])
    if "limiting" in t:
        lim["limiting"] = _get(t, "limiting", str, file, f"{w}.limiting")
    for key in ("vi_threshold", "vi_xr"):
        if key in t:
            if t.get("limiting") != "virtual_impedance":
                raise CaseError("a virtual-impedance setting needs limiting = "
                                "\"virtual_impedance\"", file=file, field=f"{w}.{key}",
                                value=t[key])
            lim[key] = _num(t, key, file, f"{w}.{key}")
    return GFM(name=str(t.get("name", f"GFM{k + 1}")), bus=_get_int(t, "bus", file, f"{w}.bus"),
               P=_num(t, "P", file, f"{w}.P"), U=_num(t, "U", file, f"{w}.U"), J=J, D=D,
               i_max=i_max, mbase=S_n, **lim)


def _read_fault(name, t, file, network) -> Fault:
    w = f"faults.{name}"
    if not isinstance(t, dict):
        raise CaseError("must be a table", file=file, field=w, value=t)
    typ = t.get("type")
    if typ in FAULT_KEYS:
        check_keys(t, FAULT_KEYS[typ], file, w)
    if typ == "slack_voltage":
        return SlackVoltageSag(U_fault=_num(t, "U_fault", file, f"{w}.U_fault", 0.0), name=name)
    if typ == "bus":
        bus = _get_int(t, "bus", file, f"{w}.bus")
        if bus not in set(network.bus.tolist()):
            raise CaseError("unknown bus", file=file, field=f"{w}.bus", value=bus)
        zf = t.get("z_f", [0.0, 0.0])
        if isinstance(zf, (int, float)) and not isinstance(zf, bool):
            zf = [0.0, zf]
        if not (isinstance(zf, list) and len(zf) == 2):
            raise CaseError("z_f must be [r, x]", file=file, field=f"{w}.z_f", value=zf)
        r = _as_float(zf[0], file, f"{w}.z_f")
        x = _as_float(zf[1], file, f"{w}.z_f")
        if r < 0:
            raise CaseError("fault resistance must be >= 0", file=file, field=f"{w}.z_f", value=zf)
        trip, ckt = None, None
        if "trip" in t:
            tr = t["trip"]
            if not (isinstance(tr, list) and len(tr) in (2, 3)
                    and all(isinstance(v, int) and not isinstance(v, bool) for v in tr[:2])
                    and (len(tr) == 2 or isinstance(tr[2], (str, int)))):
                raise CaseError('trip must be [from_bus, to_bus] or [from_bus, to_bus, '
                                '"circuit"]', file=file, field=f"{w}.trip", value=tr)
            ckt = str(tr[2]).strip() if len(tr) == 3 else None
            _check_branch(network, tr[0], tr[1], ckt, file, f"{w}.trip")
            trip = (tr[0], tr[1])
        return BusFault(bus=bus, z_f=complex(r, x), name=name, trip=trip, circuit=ckt)
    if typ == "line_outage":
        fb = _get_int(t, "from_bus", file, f"{w}.from_bus")
        tb = _get_int(t, "to_bus", file, f"{w}.to_bus")
        ckt = t.get("circuit")
        if ckt is not None and not isinstance(ckt, (str, int)):
            raise CaseError("circuit must be a string such as \"1\"", file=file,
                            field=f"{w}.circuit", value=ckt)
        ckt = None if ckt is None else str(ckt).strip()
        _check_branch(network, fb, tb, ckt, file, w)
        return LineOutage(from_bus=fb, to_bus=tb, name=name, circuit=ckt)
    raise CaseError("unknown fault type; use slack_voltage, bus or line_outage", file=file,
                    field=f"{w}.type", value=typ)


def _check_branch(network, fb, tb, ckt, file, fieldname) -> None:
    try:
        network.trip_mask(fb, tb, ckt)
    except TripError as exc:
        raise CaseError(str(exc), file=file, field=fieldname) from None


def _validate_devices(case: Case, *, machines_follow: bool = False) -> None:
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
