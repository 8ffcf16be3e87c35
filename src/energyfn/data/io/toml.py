"""TOML case files: a description of inverters, slack and faults over a MATPOWER or PSS/E
network.

``read_case(path_or_name)`` reads and validates everything into the frozen dataclasses of
:mod:`energyfn.data.case`. The file format is documented in ``docs/case-format.md``: the
schema (the allowed keys of each table), the device and fault readers, and the bundled
cases live here.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Callable

from ...errors import CaseError
from ..case import GFL, GFM, SLACK_KINDS, Base, Case, NetworkData, Slack, TripError, \
    Variant, as_float, validate_devices
from ..faults import BusFault, Fault, LineOutage, SlackVoltageSag
from .matpower import read_network

BUNDLED_CASES = ("ieee14_mixed", "ieee9_mixed", "ieee39_inverters", "ieee39_mixed", "ieee118_mixed",
                 "activsg2000_mixed")


# --------------------------------------------------------------------------------------
def bundled_dir() -> Path:
    """Directory of the bundled case files (package data, or the repo's models/)."""
    try:
        d = Path(str(resources.files("energyfn") / "models"))
        if d.is_dir():
            return d
    except (ModuleNotFoundError, TypeError):
        pass
    return Path(__file__).resolve().parents[4] / "models"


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
    :func:`energyfn.network.machines.load_case` passes it), so parsing never imports upward.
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
    S_base = as_float(base_t.get("S_base", network.base_mva), file, "base.S_base")
    f = as_float(base_t.get("f", 60.0), file, "base.f")
    if S_base <= 0:
        raise CaseError("must be positive", file=file, field="base.S_base", value=S_base)
    if f <= 0:
        raise CaseError("must be positive", file=file, field="base.f", value=f)
    omega_b = as_float(base_t.get("omega_b", 2 * math.pi * f), file, "base.omega_b")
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
                  U=as_float(sl.get("U", 1.0), file, "slack.U"), kind=kind)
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
    validate_devices(case, machines_follow="machines" in doc)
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
    return as_float(t[key], file, fieldname)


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
        r = as_float(zf[0], file, f"{w}.z_f")
        x = as_float(zf[1], file, f"{w}.z_f")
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
