"""PSS/E data: the power-flow ``.raw`` (revisions 32-35) and the dynamic ``.dyr`` file.

``read_raw`` turns a ``.raw`` into the same :class:`~energyfn.data.case.NetworkData` a MATPOWER
file gives (docs/case-format.md, "PSS/E data"):

- buses, loads, fixed and switched shunts (at BINIT), generators, branches with their line
  shunts (GI, BI, GJ, BJ: kept on the branch, so they trip with it), two- and three-winding
  transformers (CW, CZ, CM codes converted; a three-winding transformer becomes a star bus
  and three branches);
- PSS/E's two-ideal-transformer branch (t1:1, Z, 1:t2) becomes MATPOWER's one-tap branch
  with tap t1/t2 and impedance Z t2^2, which is exact;
- constant-admittance load (YP, YQ) becomes a bus shunt (exact); constant-current load (IP,
  IQ) becomes constant power at the stored |V|, with a note;
- what cannot be represented (dc lines, FACTS devices, induction machines, node-breaker
  substations) is refused with an error naming the section; what is approximated is listed
  in ``NetworkData.notes``.

``read_dyr`` reads GENCLS, GENROU, GENSAL, GENTPJ and GENTPF records, one machine per
(bus, id), reduced to the classical model (H, D, X'd on the machine base; the damper data
X''d, X'q, T''d0, T''q0 kept for the equivalent damping of docs/method.md C24). The record
layouts (number of values) follow the PSS/E Program Operation Manual and are checked; every
other record is accounted for in the notes: ignored, by kind (exciter, governor,
stabiliser, ...) and why, or "unknown record".
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ...tolerances import DATA_RTOL
from ...errors import CaseError, read_data_file

# sections in file order after the bus data; "system-wide" (rev 35) precedes the buses
_SECTIONS_33 = ("bus", "load", "fixed_shunt", "generator", "branch", "transformer", "area",
                "two_terminal_dc", "vsc_dc", "impedance_correction", "multi_terminal_dc",
                "multi_section_line", "zone", "inter_area", "owner", "facts",
                "switched_shunt", "gne", "induction_machine")
_SECTIONS_34 = ("bus", "load", "fixed_shunt", "generator", "branch", "switching_device",
                "transformer", "area", "two_terminal_dc", "vsc_dc", "impedance_correction",
                "multi_terminal_dc", "multi_section_line", "zone", "inter_area", "owner",
                "facts", "switched_shunt", "gne", "induction_machine", "substation")
# sections that change the network and that energyfn does not model: a record is an error
_REFUSED = {"two_terminal_dc": "two-terminal dc lines", "vsc_dc": "VSC dc lines",
            "multi_terminal_dc": "multi-terminal dc lines", "facts": "FACTS devices",
            "induction_machine": "induction machines", "gne": "GNE devices",
            "substation": "node-breaker substation data",
            "switching_device": "system switching devices"}
_TOKEN = re.compile(r"'[^']*'|\"[^\"]*\"|[^,\s]+|,")


def _strip_comment(line: str) -> str:
    """The line up to a '/' outside quotes."""
    q = None
    for k, ch in enumerate(line):
        if q:
            if ch == q:
                q = None
        elif ch in "'\"":
            q = ch
        elif ch == "/":
            return line[:k]
    return line


def tokens(line: str) -> list[str | None]:
    """Fields of one record line: comma- or blank-separated, quotes removed, an empty field
    between two commas ``None`` (the PSS/E default)."""
    out: list[str | None] = []
    pending = True          # a field is expected (start, or just after a comma)
    for t in _TOKEN.findall(_strip_comment(line)):
        if t == ",":
            if pending:
                out.append(None)
            pending = True
            continue
        out.append(t[1:-1].strip() if t[0] in "'\"" else t)
        pending = False
    return out


class _Rec:
    """One record (a list of lines' fields) with typed, named access for error messages."""

    def __init__(self, file: str, section: str, lineno: int, fields: list):
        self.file, self.section, self.lineno, self.f = file, section, lineno, fields

    def _where(self, k: int, name: str) -> str:
        return f"{self.section} record at line {self.lineno}, field {k + 1} ({name})"

    def num(self, k: int, name: str, default: float | None = None, line: int = 0) -> float:
        f = self.f[line]
        v = f[k] if k < len(f) else None
        if v is None:
            if default is None:
                raise CaseError("missing value", file=self.file, field=self._where(k, name))
            return float(default)
        try:
            x = float(v.replace("D", "E").replace("d", "e"))
        except ValueError:
            raise CaseError("not a number", file=self.file, field=self._where(k, name),
                            value=v) from None
        if not math.isfinite(x):
            raise CaseError("not a finite number", file=self.file, field=self._where(k, name),
                            value=v)
        return x

    def int(self, k: int, name: str, default: int | None = None, line: int = 0) -> int:
        x = self.num(k, name, default, line)
        if x != round(x):
            raise CaseError("must be an integer", file=self.file, field=self._where(k, name),
                            value=x)
        return int(x)

    def text(self, k: int, default: str = "1", line: int = 0) -> str:
        f = self.f[line]
        v = f[k] if k < len(f) else None
        return default if v is None or v == "" else v.strip()


def _records(file: str, text: str):
    """(revision, S_base, f_base, {section: [_Rec]}) of a .raw text."""
    # (rev 35's "@!" column headers are comments; the original line numbers are kept)
    numbered = [(k + 1, ln) for k, ln in enumerate(text.splitlines())
                if not ln.lstrip().startswith("@!")]
    lines = [ln for _, ln in numbered]
    lineno = [no for no, _ in numbered]
    if len(lines) < 3:
        raise CaseError("not a PSS/E .raw file (fewer than 3 header lines)", file=file)
    head = _Rec(file, "case identification", lineno[0], [tokens(lines[0])])
    ic = head.int(0, "IC", 0)
    if ic != 0:
        raise CaseError("only a base case (IC = 0) can be read, not change data", file=file,
                        field="case identification, field 1 (IC)", value=ic)
    s_base = head.num(1, "SBASE", 100.0)
    rev = head.int(2, "REV", 33)
    f_base = head.num(5, "BASFRQ", 60.0) if len(head.f[0]) > 5 else 60.0
    if rev not in (32, 33, 34, 35):
        raise CaseError("PSS/E revision not supported (32, 33, 34 and 35 are)", file=file,
                        field="case identification, field 3 (REV)", value=rev)
    if not s_base > 0:
        raise CaseError("must be positive", file=file, field="case identification, field 2 "
                        "(SBASE)", value=s_base)
    names = _SECTIONS_33 if rev <= 33 else _SECTIONS_34
    k = 3
    if rev >= 35:                   # system-wide data, up to its own "0 /" terminator
        while k < len(lines) and not _is_end(lines[k]):
            k += 1
        k += 1
    out = {name: [] for name in names}
    seen_bus: dict[str, int] = {}        # bus number (as written) -> line of its record
    sec = 0
    while k < len(lines) and sec < len(names):
        line = lines[k]
        if _is_quit(line):
            break
        if _is_end(line):
            sec += 1
            k += 1
            continue
        name = names[sec]
        if name in _REFUSED:
            raise CaseError(f"{_REFUSED[name]} are not modelled by energyfn; remove them or "
                            f"replace them by injections", file=file,
                            field=f"{name.replace('_', ' ')} data, line {lineno[k]}",
                            value=line.strip()[:60])
        n_lines = 1
        if name == "transformer":
            t = tokens(line)
            three = len(t) > 2 and t[2] not in (None, "0")
            n_lines = 5 if three else 4
        if name in ("bus", "load", "fixed_shunt", "generator", "branch", "transformer",
                    "switched_shunt", "impedance_correction"):
            if k + n_lines > len(lines):
                raise CaseError(f"{name.replace('_', ' ')} record cut off", file=file,
                                field=f"line {lineno[k]}")
            rec = _Rec(file, name.replace("_", " "), lineno[k],
                       [tokens(lines[k + j]) for j in range(n_lines)])
            _check_shape(rec, name, rev, [lineno[k + j] for j in range(n_lines)], seen_bus)
            out[name].append(rec)
        k += n_lines
    if sec < names.index("transformer") + 1:
        raise CaseError("the .raw data end before the transformer data", file=file,
                        field=f"{names[min(sec, len(names) - 1)].replace('_', ' ')} data")
    return rev, s_base, f_base, out


# fields a record may have (rev <= 33, rev >= 34; PSS/E Program Operation Manual): more is
# a record of another section, as where a section's '0 /' terminator is missing
_MAX_FIELDS = {"bus": (13, 13), "load": (14, 20), "fixed_shunt": (5, 6)}
# fields without a default that a record needs: branch X (5th), transformer line 2 X1-2
# (three-winding: up to X3-1, the 8th)
_MIN_FIELDS = {"branch": (5, "I, J, CKT, R, X")}


def _check_shape(rec: _Rec, name: str, rev: int, linenos: list, seen_bus: dict) -> None:
    """A record of the right shape for its section: its field count (found against
    expected), and in the bus data no bus number twice (the first load record repeats a
    bus: the sign of a missing end-of-bus-data '0 /')."""
    what = name.replace("_", " ")
    n = len(rec.f[0])
    top = _MAX_FIELDS.get(name, (None, None))[0 if rev <= 33 else 1]
    if top is not None and n > top:
        hint = ("is the '0 /' ending the bus data missing?" if name == "bus" else
                "is a section's '0 /' terminator missing above it?")
        raise CaseError(f"{what} record has {n} fields, a revision-{rev} {what} record at "
                        f"most {top}: {hint}", file=rec.file, field=f"{what} data, line {rec.lineno}")
    need = _MIN_FIELDS.get(name)
    if need is not None and n < need[0]:
        raise CaseError(f"{what} record has {n} field{'s' if n != 1 else ''}, expected at "
                        f"least {need[0]} "
                        f"({need[1]})", file=rec.file, field=f"{what} data, line {rec.lineno}")
    if name == "transformer":
        three = len(rec.f) == 5
        want = 8 if three else 2
        if len(rec.f[1]) < want:
            raise CaseError(f"transformer record's line 2 has {len(rec.f[1])} field"
                            f"{'s' if len(rec.f[1]) != 1 else ''}, "
                            f"expected at least {want} (R1-2, X1-2"
                            + (", SBASE1-2, R2-3, X2-3, SBASE2-3, R3-1, X3-1" if three else "")
                            + ")", file=rec.file, field=f"transformer data, line {linenos[1]}")
    if name == "bus" and n and rec.f[0][0] is not None:
        b = rec.f[0][0]
        if b in seen_bus:
            raise CaseError(f"bus {b} at line {rec.lineno} repeats the bus record of line "
                            f"{seen_bus[b]}: bus data not terminated by '0 /' before the load "
                            f"data, or a duplicate bus number", file=rec.file,
                            field=f"bus data, line {rec.lineno}")
        seen_bus[b] = rec.lineno


def _is_end(line: str) -> bool:
    t = tokens(line)
    return bool(t) and t[0] == "0" and len(t) == 1


def _is_quit(line: str) -> bool:
    t = tokens(line)
    return bool(t) and t[0] in ("Q", "q") and len(t) == 1


def _gen_cols(rev: int) -> dict[str, int]:
    """Positions of the generator fields used (rev >= 34 inserts NREG after IREG)."""
    s = 1 if rev >= 34 else 0
    return {"PG": 2, "QG": 3, "VS": 6, "MBASE": 8 + s, "ZR": 9 + s, "ZX": 10 + s,
            "RT": 11 + s, "XT": 12 + s, "STAT": 14 + s}


def _branch_cols(rev: int) -> dict[str, int]:
    """Positions of the branch fields used (rev >= 34: NAME and twelve ratings)."""
    if rev >= 34:
        return {"GI": 19, "BI": 20, "GJ": 21, "BJ": 22, "ST": 23}
    return {"GI": 9, "BI": 10, "GJ": 11, "BJ": 12, "ST": 13}


def read_raw(path: str | Path) -> dict:
    """A PSS/E ``.raw`` file as the fields of :class:`~energyfn.data.case.NetworkData` (see the
    module text; :func:`energyfn.data.io.matpower.read_network` makes the object)."""
    file = str(path)
    rev, Sb, f_base, recs = _records(file, read_data_file(path, "PSS/E .raw file"))
    notes: list[str] = []
    bus, kv, typ, vm, va = _buses(recs["bus"], file)
    idx = {b: k for k, b in enumerate(bus)}
    nb = len(bus)

    def at(rec, k, name, absolute=False):
        b = rec.int(k, name)
        b = abs(b) if absolute else b        # a negative branch end marks the metered end
        if b not in idx:
            raise CaseError("unknown bus", file=file, field=rec._where(k, name), value=b)
        return idx[b]

    Pd, Qd, Gs, Bs = _loads_and_shunts(recs, rev, at, bus, vm, Sb, notes)
    gens = _generators(recs["generator"], rev, at, bus, notes, Sb)
    typ = _bus_types_by_status(bus, typ, gens, notes)
    br = _branches(recs["branch"], rev, at)
    xf, star = _transformers(recs["transformer"], at, kv, Sb, bus, vm, va, notes)
    for k, (b_, v_, a_) in enumerate(star):
        idx[b_] = nb + k
    if star:
        bus = bus + [s[0] for s in star]
        vm = np.concatenate([vm, [s[1] for s in star]])
        va = np.concatenate([va, [s[2] for s in star]])
        typ = typ + [1] * len(star)
        z = np.zeros(len(star))
        Pd, Qd, Gs, Bs = (np.concatenate([a, z]) for a in (Pd, Qd, Gs, Bs))
    _unique_circuits(br + xf, bus)
    cols = list(zip(*(br + xf))) if br or xf else [()] * 12
    f_i, t_i, r_, x_, b_, tap, shift, st, shf, sht, ckt, _ = cols
    bnum = np.asarray(bus, dtype=int)
    out = dict(
        source=file, base_mva=Sb, bus=bnum, Pd=Pd, Qd=Qd, Gs=Gs, Bs=Bs,
        f_bus=bnum[np.asarray(f_i, dtype=int)], t_bus=bnum[np.asarray(t_i, dtype=int)],
        r=np.asarray(r_, float), x=np.asarray(x_, float), b=np.asarray(b_, float),
        tap=np.asarray(tap, float), shift_deg=np.asarray(shift, float),
        status=np.asarray(st, int), sh_f=np.asarray(shf, complex),
        sh_t=np.asarray(sht, complex),
        gen_bus=np.asarray([g["bus"] for g in gens], dtype=int),
        gen_Pg=np.asarray([g["PG"] for g in gens]), gen_Qg=np.asarray([g["QG"] for g in gens]),
        gen_Vg=np.asarray([g["VS"] for g in gens]),
        gen_mbase=np.asarray([g["MBASE"] for g in gens]),
        gen_status=np.asarray([g["STAT"] for g in gens], dtype=int),
        gen_id=tuple(g["id"] for g in gens), gen_xsource=np.asarray([g["ZX"] for g in gens]),
        bus_type=np.asarray(typ, dtype=int), bus_Vm=vm, bus_Va=va, f_base=f_base,
        revision=rev, ckt=tuple(ckt))
    _dead_buses(out, notes)
    return _drop_isolated(out, notes)


def _listed(nums, most: int = 10) -> str:
    """Bus numbers for a note: '3, 7, 9' and a count past the first ``most``."""
    more = f" and {len(nums) - most} more" if len(nums) > most else ""
    return ", ".join(str(n) for n in nums[:most]) + more


def _unique_circuits(branches, bus) -> None:
    """PSS/E names a branch by (I, J, CKT): two branches or transformers with the same
    buses and circuit id would make a trip ambiguous."""
    seen = {}
    for i, j, *_, ckt, rec in branches:
        key = (min(i, j), max(i, j), ckt)
        if key in seen:
            raise CaseError(f"two branches {bus[i]}-{bus[j]} with circuit id {ckt} (the "
                            f"other at line {seen[key]}): give each circuit its own CKT",
                            file=rec.file, field=f"{rec.section} record at line {rec.lineno}, "
                            f"CKT")
        seen[key] = rec.lineno


def _sized(r: _Rec, k: int, name: str, Sb: float, default=0) -> float:
    """A power field (MW, Mvar) within MAX_PU x SBASE: a load of 1e300 MW is a typo, and it
    would overflow the power flow."""
    x = r.num(k, name, default)
    if abs(x) > MAX_PU * Sb:
        raise CaseError(f"out of range (more than {MAX_PU:g} x SBASE = {MAX_PU * Sb:g})",
                        file=r.file, field=r._where(k, name), value=x)
    return x


def _loads_and_shunts(recs, rev, at, bus, vm, Sb, notes):
    """(Pd, Qd, Gs, Bs) per bus of the in-service loads, fixed and switched shunts."""
    Pd, Qd, Gs, Bs = (np.zeros(len(bus)) for _ in range(4))
    for r in recs["load"]:
        i = at(r, 0, "I")
        if r.int(2, "STATUS", 1) == 0:
            continue
        pl, ql, ip, iq, yp, yq = (_sized(r, 5 + j, nm, Sb)
                                  for j, nm in enumerate(("PL", "QL", "IP", "IQ", "YP", "YQ")))
        if ip or iq:
            notes.append(f"load at bus {bus[i]} id {r.text(1)}: constant-current part "
                         f"(IP {ip:g} MW, IQ {iq:g} Mvar at 1 p.u.) taken as constant power at "
                         f"the stored |V| = {vm[i]:.4f}")
        Pd[i] += pl + ip * vm[i]
        Qd[i] += ql + iq * vm[i]
        Gs[i] += yp                    # MW consumed at 1 p.u.
        Bs[i] += yq                    # Mvar injected at 1 p.u. (YQ < 0 inductive)
    for r in recs["fixed_shunt"]:
        i = at(r, 0, "I")
        if r.int(2, "STATUS", 1):
            Gs[i] += _sized(r, 3, "GL", Sb)
            Bs[i] += _sized(r, 4, "BL", Sb)
    sw_b = 10 if rev >= 34 else 9          # BINIT (rev 35 adds ID, rev 34 SWREG and NREG)
    sw_st = 3
    if rev >= 35:
        sw_b, sw_st = 11, 4
    for r in recs["switched_shunt"]:
        i = at(r, 0, "I")
        if r.int(sw_st, "STAT", 1):
            binit = _sized(r, sw_b, "BINIT", Sb)
            Bs[i] += binit
            notes.append(f"switched shunt at bus {bus[i]}: fixed at BINIT = {binit:g} Mvar "
                         f"(no switching)")
    return Pd, Qd, Gs, Bs


def _bus_types_by_status(bus, typ, gens, notes) -> list[int]:
    """Bus types as the generator status leaves them: a PV bus (IDE = 2) whose generators
    are all off-line (or that has none) is a PQ bus; a swing bus without one is noted (the
    infinite bus stands in for it; a machine slack needs one)."""
    live = {g["bus"] for g in gens if g["STAT"] != 0}
    some = {g["bus"] for g in gens}
    out, pq = list(typ), []
    for k, (b, t) in enumerate(zip(bus, typ)):
        if t == 2 and b not in live:
            out[k] = 1
            pq.append(b)
        elif t == 3 and b not in live:
            notes.append(f"swing bus {b} has no in-service generator"
                         + (" (its units are off-line)" if b in some else "")
                         + ": an infinite bus stands in for it; a machine slack needs one")
    if pq:
        off = sum(1 for b in pq if b in some)
        notes.append(f"{len(pq)} PV bus{'es' if len(pq) > 1 else ''} (IDE = 2) with no "
                     f"in-service generator taken as PQ"
                     + (f" ({off} with their units off-line, STAT = 0)" if off else "")
                     + f": {_listed(pq)}")
    return out


def _dead_buses(d: dict, notes: list) -> None:
    """Buses left with no in-service branch and nothing in service on them (a star bus of a
    three-winding transformer out of service, a bus whose branches are all open) are taken
    as isolated (IDE = 4), with a note: they would make the power flow singular. A bus with
    load or an in-service unit is left for the island check to refuse."""
    on = d["status"] > 0
    linked = set(d["f_bus"][on].tolist()) | set(d["t_bus"][on].tolist())
    units = set(d["gen_bus"][d["gen_status"] > 0].tolist())
    empty = ((d["Pd"] == 0) & (d["Qd"] == 0) & (d["Gs"] == 0) & (d["Bs"] == 0))
    dead = [k for k, b in enumerate(d["bus"].tolist())
            if d["bus_type"][k] in (1, 2) and b not in linked and b not in units and empty[k]]
    if dead:
        d["bus_type"] = d["bus_type"].copy()
        d["bus_type"][dead] = 4
        nums = d["bus"][dead].tolist()
        notes.append(f"{len(dead)} bus{'es' if len(dead) > 1 else ''} with no in-service "
                     f"branch and nothing in service taken as isolated (IDE = 4): {_listed(nums)}")


MAX_PU = 1e6     # |MW|, |Mvar| above 1e6 x baseMVA is not data: it overflows the power flow


def check_magnitudes(src: str, base: float, bus, cols: dict, where: str) -> None:
    """(Both readers, .raw and .m.) Loads, shunts and dispatch within 1e6 p.u. (a load of 1e300 MW is a typo, and it
    would overflow the power flow): the first one out of range is named by ``where``
    (formatted with the bus ``b`` and the field ``f``) and its value."""
    for f, v in cols.items():
        bad = np.flatnonzero(np.abs(v) > MAX_PU * base)
        if bad.size:
            k = int(bad[0])
            raise CaseError(f"out of range (more than {MAX_PU:g} x baseMVA = "
                            f"{MAX_PU * base:g})", file=src,
                            field=where.format(b=int(bus[k]), f=f), value=float(v[k]))


def _drop_isolated(d: dict, notes: list) -> dict:
    """The fields without the isolated buses (IDE = 4) and what hangs on them: their loads
    and shunts, generators and branches (out of service there anyway), with a note."""
    iso = d["bus"][d["bus_type"] == 4]
    if iso.size == 0:
        return {**d, "notes": tuple(notes)}
    keep = d["bus_type"] != 4
    br = ~(np.isin(d["f_bus"], iso) | np.isin(d["t_bus"], iso))
    gk = ~np.isin(d["gen_bus"], iso)
    lost = int(np.sum(d["status"][~br] > 0)) + int(np.sum(d["gen_status"][~gk] > 0))
    notes.append(f"{iso.size} isolated buses (IDE = 4) left out with {int(np.sum(~br))} "
                 f"branches and {int(np.sum(~gk))} generators at them"
                 + (f" ({lost} of them marked in service)" if lost else "") + f": "
                 f"{_listed(iso.tolist())}")
    out = dict(d)
    for k in ("bus", "Pd", "Qd", "Gs", "Bs", "bus_type", "bus_Vm", "bus_Va"):
        out[k] = d[k][keep]
    for k in ("f_bus", "t_bus", "r", "x", "b", "tap", "shift_deg", "status", "sh_f", "sh_t"):
        out[k] = d[k][br]
    for k in ("gen_bus", "gen_Pg", "gen_Qg", "gen_Vg", "gen_mbase", "gen_status",
              "gen_xsource"):
        out[k] = d[k][gk]
    out["gen_id"] = tuple(i for i, g in zip(d["gen_id"], gk) if g)
    out["ckt"] = tuple(c for c, keep_br in zip(d["ckt"], br) if keep_br)
    out["notes"] = tuple(notes)
    return out


def _buses(recs, file):
    bus, kv, typ, vm, va = [], [], [], [], []
    for r in recs:
        b = r.int(0, "I")
        if b in bus:
            raise CaseError("duplicate bus number", file=file, field=r._where(0, "I"), value=b)
        t = r.int(3, "IDE", 1)
        if t not in (1, 2, 3, 4):
            raise CaseError("bus type must be 1, 2, 3 or 4", file=file,
                            field=r._where(3, "IDE"), value=t)
        bus.append(b)
        kv.append(r.num(2, "BASKV", 0))
        typ.append(t)
        vm.append(r.num(7, "VM", 1))
        va.append(r.num(8, "VA", 0))
    if not bus:
        raise CaseError("no bus data", file=file, field="bus data")
    return bus, np.asarray(kv), typ, np.asarray(vm), np.asarray(va)


def _generators(recs, rev, at, bus, notes, Sb=100.0):
    c = _gen_cols(rev)
    out, seen = [], set()
    for r in recs:
        i = at(r, 0, "I")
        gid = r.text(1)
        if (bus[i], gid) in seen:
            raise CaseError(f"two generators at bus {bus[i]} with id {gid}", file=r.file,
                            field=r._where(1, "ID"))
        seen.add((bus[i], gid))
        g = {"bus": bus[i], "id": gid}
        for name, dflt in (("PG", 0), ("QG", 0), ("VS", 1), ("MBASE", 0), ("ZX", 1),
                           ("RT", 0), ("XT", 0), ("STAT", 1)):
            g[name] = (_sized(r, c[name], name, Sb, dflt) if name in ("PG", "QG") else
                       r.num(c[name], name, dflt))
        if g["MBASE"] <= 0:
            raise CaseError("must be positive", file=r.file, field=r._where(c["MBASE"], "MBASE"),
                            value=g["MBASE"])
        if g["RT"] or g["XT"]:
            notes.append(f"generator at bus {bus[i]} id {gid}: step-up transformer in the "
                         f"generator record (RT, XT) ignored; model it as a transformer")
        out.append(g)
    return out


def _branches(recs, rev, at):
    c = _branch_cols(rev)
    out = []
    for r in recs:
        i, j = at(r, 0, "I", absolute=True), at(r, 1, "J", absolute=True)
        on = r.int(c["ST"], "ST", 1) != 0       # an open jumper is common data: kept out
        if on and r.num(3, "R", 0) == 0 and r.num(4, "X") == 0:
            raise CaseError("zero-impedance branch (a PSS/E jumper): merge its buses in the "
                            "data", file=r.file, field=r._where(4, "X"), value=0.0)
        if r.num(3, "R", 0) < 0:
            raise CaseError("negative resistance", file=r.file, field=r._where(3, "R"),
                            value=r.num(3, "R", 0))
        out.append((i, j, r.num(3, "R", 0), r.num(4, "X"), r.num(5, "B", 0), 0.0, 0.0,
                    r.int(c["ST"], "ST", 1),
                    complex(r.num(c["GI"], "GI", 0), r.num(c["BI"], "BI", 0)),
                    complex(r.num(c["GJ"], "GJ", 0), r.num(c["BJ"], "BJ", 0)),
                    r.text(2, "1"), r))
    return out


def _ratio(rec, line, cw, kv_bus, name):
    """The off-nominal turns ratio of one winding in p.u. of its bus base (CW 1, 2, 3)."""
    w = rec.num(0, f"WINDV{name}", 1.0, line=line)
    nomv = rec.num(1, f"NOMV{name}", 0.0, line=line)
    if cw == 1:
        t = w
    elif cw == 2:
        if kv_bus <= 0:
            raise CaseError("CW = 2 (winding voltage in kV) needs the bus base kV", file=rec.file,
                            field=rec._where(0, f"WINDV{name}"), value=kv_bus)
        t = w / kv_bus
    elif cw == 3:
        t = w * (nomv / kv_bus if nomv and kv_bus > 0 else 1.0)
    else:
        raise CaseError("CW must be 1, 2 or 3", file=rec.file, field=rec._where(4, "CW"), value=cw)
    if t == 0:
        t = 1.0                       # PSS/E: WINDV = 0 means nominal
    return t, rec.num(2, f"ANG{name}", 0.0, line=line)


def _impedance(rec, cz, k, Sb):
    """Winding-pair impedance k (0: 1-2, 1: 2-3, 2: 3-1) in p.u. on the system base."""
    nm = ("1-2", "2-3", "3-1")[k]
    r = rec.num(3 * k, f"R{nm}", 0.0, line=1)
    x = rec.num(3 * k + 1, f"X{nm}", line=1)
    sbase = rec.num(3 * k + 2, f"SBASE{nm}", Sb, line=1) if cz != 1 else Sb
    if cz not in (1, 2, 3):
        raise CaseError("CZ must be 1, 2 or 3", file=rec.file, field=rec._where(5, "CZ"), value=cz)
    if sbase <= 0:
        raise CaseError("must be positive", file=rec.file,
                        field=rec._where(3 * k + 2, f"SBASE{nm}"), value=sbase)
    if r == 0 and x == 0:
        raise CaseError("zero transformer impedance", file=rec.file,
                        field=rec._where(3 * k + 1, f"X{nm}"), value=0.0)
    if cz == 3:                       # load loss in W and |Z| in p.u. on SBASE
        r = r / (sbase * 1e6)
        if x < r:
            raise CaseError("|Z| smaller than the resistance from the load loss", file=rec.file,
                            field=rec._where(3 * k + 1, f"X{nm}"), value=x)
        x = math.sqrt(x * x - r * r)
    return complex(r, x) * Sb / sbase


def _magnetising(rec, cm, Sb):
    """Magnetising admittance at the winding-1 bus, p.u. on the system base (CM 1, 2)."""
    g, b = rec.num(7, "MAG1", 0.0), rec.num(8, "MAG2", 0.0)
    if cm == 1:
        return complex(g, b)
    if cm == 2:                       # no-load loss in W, exciting current in p.u. on SBASE1-2
        sbase = rec.num(2, "SBASE1-2", Sb, line=1)
        g = g / (sbase * 1e6)
        bm = math.sqrt(max(b * b - g * g, 0.0))
        return complex(g, -bm) * sbase / Sb
    raise CaseError("CM must be 1 or 2", file=rec.file, field=rec._where(6, "CM"), value=cm)


def _transformers(recs, at, kv, Sb, bus, vm, va, notes):
    """Branch tuples (i, j, r, x, b, tap, shift, status, shunt_from, shunt_to) of the
    transformers, and the star buses (number, |V|, angle) of the three-winding ones."""
    out, star = [], []
    next_bus = max(bus) + 1
    for rec in recs:
        ends = [at(rec, 0, "I", absolute=True), at(rec, 1, "J", absolute=True)]
        three = len(rec.f) == 5
        if three:
            ends.append(at(rec, 2, "K", absolute=True))
        cw, cz, cm = rec.int(4, "CW", 1), rec.int(5, "CZ", 1), rec.int(6, "CM", 1)
        stat = rec.int(11, "STAT", 1)
        # winding-1 voltage base (NOMV1) against the bus base: impedances on the winding
        # base (CZ 2, 3) scale by (NOMV1/BASKV)^2 to the bus base, admittances (CM 2) by
        # its inverse
        nomv, kvi = rec.num(1, "NOMV1", 0.0, line=2), kv[ends[0]]
        vr2 = (nomv / kvi) ** 2 if nomv and kvi > 0 else 1.0
        who = f"transformer {bus[ends[0]]}-{bus[ends[1]]}" + (f"-{bus[ends[2]]}" if three else "")
        if three:                     # (the winding voltage bases are not applied here)
            vr2 = 1.0
            if nomv and kvi > 0 and abs(nomv - kvi) > DATA_RTOL * nomv and (cz != 1 or cm == 2):
                notes.append(f"{who}: winding-base data taken on the bus base kV, not NOMV1 = "
                             f"{nomv:g} kV (three-winding)")
        elif vr2 != 1.0 and (cz != 1 or cm == 2):
            notes.append(f"{who}: winding-base data (NOMV1 = {nomv:g} kV) converted to the bus "
                         f"base ({kvi:g} kV)")
        ymag = _magnetising(rec, cm, Sb) / (vr2 if cm == 2 else 1.0)
        tab = rec.f[2][13] if len(rec.f[2]) > 13 else None
        if tab not in (None, "0") and len(rec.f[2]) < 20:      # (rev 32/33 position)
            notes.append(f"{who}: impedance correction table {tab} ignored (the impedance at "
                         f"the nominal tap is used)")
        taps = [_ratio(rec, 2 + w, cw, kv[ends[w]], str(w + 1)) for w in range(len(ends))]
        if not three:
            (t1, ang), (t2, _) = taps
            z = _impedance(rec, cz, 0, Sb) * (vr2 if cz != 1 else 1.0) * t2 * t2
            out.append((ends[0], ends[1], z.real, z.imag, 0.0, t1 / t2, ang, int(stat != 0),
                        ymag, 0j, rec.text(3, "1"), rec))
            continue
        z12, z23, z31 = (_impedance(rec, cz, k, Sb) for k in range(3))
        zw = ((z12 + z31 - z23) / 2, (z12 + z23 - z31) / 2, (z31 + z23 - z12) / 2)
        s = next_bus + len(star)
        star.append((s, rec.num(9, "VMSTAR", 1.0, line=1), rec.num(10, "ANSTAR", 0.0, line=1)))
        off = {0: (), 1: (), 2: (1,), 3: (2,), 4: (0,)}.get(stat, ())
        for w in range(3):
            on = int(stat != 0 and w not in off)
            out.append((ends[w], -(len(star)), zw[w].real, zw[w].imag, 0.0, taps[w][0],
                        taps[w][1], on, ymag if w == 0 else 0j, 0j, rec.text(3, "1"), rec))
    nb = len(bus)
    # star buses get the indices after the file's buses (-k: the k-th star bus)
    out = [(i, nb - j - 1 if j < 0 else j, *rest) for i, j, *rest in out]
    return out, star


# machine records: values expected after IBUS, 'MODEL', ID (PSS/E Program Operation Manual,
# the CONs J, J+1, ...; ANDES's andes/io/psse-dyr.yaml reads GENCLS, GENROU, GENSAL alike)
# and the position of each value used
_ROUND = {"Td0pp": 1, "Tq0pp": 3, "H": 4, "D": 5, "xq": 7, "xd_p": 8, "xq_p": 9, "xd_pp": 10}
DYR_MODELS = {
    "GENCLS": (2, {"H": 0, "D": 1}),
    "GENROU": (14, _ROUND),
    "GENTPF": (14, _ROUND),
    "GENTPJ": (15, _ROUND),                  # (the 15th value is Kis)
    "GENSAL": (12, {"Td0pp": 1, "Tq0pp": 2, "H": 3, "D": 4, "xq": 6, "xd_p": 7, "xd_pp": 8}),
}
# what the classical reduction keeps and drops of each detailed model (docs/method.md C15, C24)
_DROPPED = {
    "GENROU": "T'd0, T'q0, Xd, Xq, X'q, Xl and saturation S(1.0), S(1.2) dropped",
    "GENTPF": "T'd0, T'q0, Xd, Xq, X'q, Xl and saturation S(1.0), S(1.2) dropped",
    "GENTPJ": "T'd0, T'q0, Xd, Xq, X'q, Xl, saturation S(1.0), S(1.2) and Kis dropped",
    "GENSAL": "T'd0, Xd, Xl and saturation S(1.0), S(1.2) dropped",
}
# records read and ignored, by kind: (plural noun, why)
_IGNORED_KINDS = {
    "exciter": ("exciters", "field voltage held constant: E' constant behind X'd"),
    "governor": ("governors", "mechanical power held constant"),
    "stabiliser": ("power-system stabilisers", "no stabilising signal: field held constant"),
    "compensator": ("voltage compensators", "field held constant"),
    "converter": ("converter-control models", "not modelled: the unit is a classical machine "
                  "or an inverter of the case file"),
    "event": ("ANDES event records", "not PSS/E dynamic data: faults and switching come from "
              "the case file"),
}
_IGNORED = {
    **{m: "exciter" for m in ("EXDC2", "ESST3A", "IEEEX1", "SEXS", "EXST1", "ESDC1A",
                              "ESDC2A", "ESST1A", "ESST4B", "ESAC1A", "ESAC6A", "SCRX",
                              "EXPIC1", "AC8B", "EXAC1", "EXAC2", "EXAC4", "IEEET1", "IEEET2",
                              "IEEET3", "ESAC2A", "ESAC4A", "ESAC5A", "ESDC1", "EXAC3",
                              "EXST2", "EXST3", "ESST2A", "ESST5B", "REXS", "URST5T")},
    **{m: "governor" for m in ("TGOV1", "IEEEG1", "GAST", "GGOV1", "HYGOV", "IEESGO",
                               "HYGOV4", "IEEEG2", "IEEEG3", "TGOV1N", "WSIEG1", "GAST2A",
                               "DEGOV1", "HYGOVM", "IEEEG1SB")},
    **{m: "stabiliser" for m in ("IEEEST", "ST2CUT", "STAB2A", "STAB1", "PSS1A", "PSS2A",
                                 "PSS2B", "PSS3B", "PSS4B", "STBSVC")},
    **{m: "compensator" for m in ("IEEEVC", "COMP", "COMPCC")},
    **{m: "converter" for m in ("REGCA1", "REECA1", "REECB1", "REPCA1", "WTDTA1", "WTARA1",
                                "WTPTA1", "WTTQA1", "REGCAU1", "REECCU1", "REGCB1", "REGCC1")},
    **{m: "event" for m in ("TOGGLE", "FAULT", "ALTER", "TOGGLER")},
}


def _dyr_records(text: str):
    """(first line number, text) of every '/'-terminated record of a .dyr file; what
    follows the '/' on its line is a comment."""
    rec, start = [], None
    for no, line in enumerate(text.splitlines(), 1):
        body, slash, _ = line.partition("/")
        if body.strip() and start is None:
            start = no
        rec.append(body)
        if slash:
            if start is not None:
                yield start, " ".join(rec)
            rec, start = [], None
    if start is not None:
        yield start, " ".join(rec)


def read_dyr(path, notes: list | None = None) -> dict[tuple[int, str], dict]:
    """Machine data of a PSS/E ``.dyr`` file, keyed by (bus, id): ``model``, ``H`` (s), ``D``
    (p.u.), and for the detailed models ``xd_p`` (X'd) and the damper data ``xd_pp``,
    ``xq_p``, ``xq_pp``, ``Td0pp``, ``Tq0pp``, ``xq`` (p.u. on the machine base, s), read
    for the damping of docs/method.md C24. GENROU, GENSAL, GENTPJ and GENTPF are reduced to
    the classical model. Every other record is accounted for in ``notes`` (appended to when
    given): by model, with counts, what is used and how and what is ignored and why. A
    machine record with the wrong number of values, a value that is not a number, or a
    repeated machine raises a CaseError naming the line."""
    file = str(path)
    text = read_data_file(path, "PSS/E .dyr file")
    out: dict[tuple[int, str], dict] = {}
    seen: dict[str, list] = {}
    for line0, rec in _dyr_records(text):
        tok = [t for t in tokens(rec) if t is not None]
        if not tok:
            continue
        name = tok[1].strip() if len(tok) > 1 else tok[0]
        seen.setdefault(name, []).append(line0)
        model = name.upper()
        if model not in DYR_MODELS:
            continue
        key, d = _machine_record(file, line0, model, tok)
        if key in out:
            raise CaseError(f"two machine records ({out[key]['model']}, {model}) for one "
                            f"machine", file=file, field=f"record at line {line0}",
                            value=f"bus {key[0]} id {key[1]}")
        out[key] = d
    if notes is not None:
        notes.extend(dyr_notes(seen))
    return out


def _machine_record(file: str, line0: int, model: str, tok: list) -> tuple:
    """((bus, id), values) of one machine record, its field count checked first (a short
    record would shift every later value onto the wrong name)."""
    n, pos = DYR_MODELS[model]
    vals = tok[3:]
    if len(tok) < 3 or len(vals) != n:
        raise CaseError(f"{model} record at line {line0}: {max(len(vals), 0)} values, "
                        f"expected {n}", file=file, field=f"{model} record at line {line0}")
    try:
        bus = int(tok[0])
    except ValueError:
        raise CaseError("bus number not an integer", file=file,
                        field=f"{model} record at line {line0}, IBUS", value=tok[0]) from None
    d: dict = {"model": model}
    for name, k in pos.items():
        try:
            d[name] = float(vals[k].replace("D", "E").replace("d", "e"))
        except ValueError:
            raise CaseError("not a number", file=file, field=f"{model} record at line "
                            f"{line0}, value {k + 1} ({name})", value=vals[k]) from None
        if not math.isfinite(d[name]):
            raise CaseError("not a finite number", file=file, field=f"{model} record at "
                            f"line {line0}, value {k + 1} ({name})", value=vals[k])
    if model == "GENSAL":              # salient pole: no q-axis transient circuit
        d["xq_p"] = d["xq"]
    if "xd_pp" in d:
        d["xq_pp"] = d["xd_pp"]        # GENROU, GENSAL, GENTPx: X''q = X''d
    return (bus, tok[2].strip()), d


def _plural(n: int, word: str, many: str | None = None) -> str:
    return f"{n} {word if n == 1 else (many or word + 's')}"


def dyr_notes(seen: dict[str, list]) -> list[str]:
    """One note per model of a .dyr file (``seen``: model -> line numbers of its records):
    machines used and how, other records ignored and why, grouped by kind with counts."""
    out = []
    for name in sorted(m for m in seen if m.upper() in DYR_MODELS):
        n, model = len(seen[name]), name.upper()
        if model == "GENCLS":
            out.append(f".dyr: {_plural(n, 'GENCLS record')} used as is (classical: H, D; "
                       f"X'd is the .raw ZSORCE)")
        else:
            out.append(f".dyr: {_plural(n, f'{model} record')} reduced to the classical model "
                       f"(E' constant behind X'd, H, D); {_DROPPED[model]}; X''d, X'q, "
                       f"T''d0, T''q0 used only for the damper damping (C24, case new "
                       f"--damping dampers)")
    kinds: dict[str, list] = {k: [] for k in _IGNORED_KINDS}
    unknown = []
    for model in sorted(m for m in seen if m.upper() not in DYR_MODELS):
        kind = _IGNORED.get(model.upper())
        (kinds[kind] if kind else unknown).append(model)
    for kind, models in kinds.items():
        if not models:
            continue
        noun, why = _IGNORED_KINDS[kind]
        total = sum(len(seen[m]) for m in models)
        each = ", ".join(f"{len(seen[m])} {m}" for m in models)
        out.append(f".dyr: ignored {total} {noun if total != 1 else noun[:-1]} ({each}): {why}")
    for model in unknown:
        lines = seen[model]
        at = ", ".join(str(x) for x in lines[:5]) + (" ..." if len(lines) > 5 else "")
        out.append(f".dyr: {_plural(len(lines), f'{model} record')} ignored: unknown record "
                   f"(line{'s' if len(lines) > 1 else ''} {at})")
    return out
