"""Synchronous machines beside the inverters, initialised from an AC power flow.

A classical machine (E' constant behind x'_d, 2H dω/dt = P_m - P_e - D ω) is the VSG
equation (13) with J = 2H S_n/S_base and D on the system base, on an internal node joined
to its terminal bus by j x'_d (docs/method.md C15). So a machine is a GFM device on a new
internal bus: the network gains the internal nodes, and the model, the energy function, the
UEP search, the simulator and the sensitivities take machines without special cases.

The operating point comes from the power flow of the network with the machines at their
MATPOWER dispatch (P_g, |V| set-point: PV buses), GFM inverters at (P, U) (PV), GFL
inverters at (P, Q) (PQ), loads at constant power, the slack at (U, 0). Then
E' = V_t + j x'_d I_g with I_g = conj(S_g / V_t), and the loads become constant impedances
at the solved voltages (``loads = "powerflow"``, default) or at |V| = 1 (``"unity"``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..tolerances import DATA_RTOL
from ..data.case import GFM, Case
from ..data.io.toml import MACHINE_KEYS, MACHINE_OVERRIDE_KEYS, check_keys, read_case
from ..errors import CaseError

MACHINE_DEFAULTS = {"H": 4.0, "D": 1.0, "xd_p": 0.25}   # H s and D, x'_d p.u. on S_n
# S_n is the generator's mBase, raised to |S_g| / 0.9 where the data give a smaller rating


def machine_generators(case: Case) -> list[int]:
    """Indices of the in-service generators that become machines: not at an inverter bus,
    nor at the slack bus when that is an infinite bus."""
    net = case.network
    inv = {d.bus for d in (*case.gfl, *case.gfm)}
    skip = inv | ({case.slack.bus} if case.slack.infinite else set())
    out = [k for k in range(net.gen_bus.size)
           if net.gen_status[k] > 0 and int(net.gen_bus[k]) not in skip]
    if net.bus_type.size == net.n_bus:
        types = dict(zip(net.bus.tolist(), net.bus_type.tolist()))
        for k in out:      # a machine regulates |V|: at a PQ bus the data contradict that
            b = int(net.gen_bus[k])
            if types.get(b) == 1:
                where = (f"bus {b} IDE" if net.revision else f"mpc.bus[{b}].BUS_TYPE")
                raise CaseError(f"bus {b} is a PQ bus (type 1) with an in-service generator "
                                f"(id {net.generator_id(k)}): make it a PV bus (type 2) if the "
                                f"unit regulates its voltage, or take the unit out of service",
                                file=net.source, field=where)
    return out


def power_flow(case: Case, machines: list[int]):
    """The AC power flow of the case: returns (PowerFlow, bus index map)."""
    from .reduction import build_ybus
    from .powerflow import solve_power_flow

    net = case.network
    Sb = case.base.S_base
    idx = {int(b): k for k, b in enumerate(net.bus)}
    # (the slack is the power flow's reference bus whatever its dynamic model)
    Y = build_ybus(replace(case, gfl=(), gfm=(), slack=replace(case.slack, kind="infinite_bus")),
                   loads=False).Y
    P = -net.Pd / Sb
    Q = -net.Qd / Sb
    Vm = np.ones(net.n_bus)
    pv = set()
    for k in machines:
        b = idx[int(net.gen_bus[k])]
        P[b] += net.gen_Pg[k] / Sb
        Vm[b] = net.gen_Vg[k]
        pv.add(b)
    for g in case.gfm:
        b = idx[g.bus]
        P[b] += g.P
        Vm[b] = g.U
        pv.add(b)
    for g in case.gfl:
        b = idx[g.bus]
        P[b] += g.P
        Q[b] += g.Q
    sl = idx[case.slack.bus]
    Vm[sl] = case.slack.U
    pv.discard(sl)
    pvs = np.array(sorted(pv), dtype=int)
    # start from the solution stored in the MATPOWER file where there is one, else flat
    stored = net.bus_Vm.size == net.n_bus and np.any(net.bus_Va != 0)
    if stored:
        pq = np.setdiff1d(np.arange(net.n_bus), np.append(pvs, sl))
        Vm[pq] = net.bus_Vm[pq]
    Va0 = np.deg2rad(net.bus_Va - net.bus_Va[sl]) if stored else None
    # (named by its network data: a case made from a bare .raw/.m lives in a temporary file)
    pf = solve_power_flow(Y, sl, pvs, P, Q, Vm, name=str(net.source or case.file), Va0=Va0,
                          buses=net.bus)
    return pf, idx


def with_machines(case: Case, spec: dict) -> Case:
    """``case`` with every generator of :func:`machine_generators` as a classical machine.

    ``spec``: ``H``, ``D``, ``xd_p`` defaults (machine base), ``dyr`` a PSS/E dynamic-data
    file (GENCLS, GENROU, GENSAL per bus), ``override`` a list of tables with ``bus`` and any
    of those (applied last), ``loads`` ("powerflow" | "unity").
    """
    file = case.file
    net = case.network
    Sb = case.base.S_base
    check_keys(spec, MACHINE_KEYS + ("damping",), file, "machines")
    gens = machine_generators(case)
    if not case.slack.infinite and not any(int(net.gen_bus[k]) == case.slack.bus for k in gens):
        raise CaseError("a machine slack needs an in-service generator at the slack bus (its "
                        "power would have no source)", file=file, field="slack.bus",
                        value=case.slack.bus)
    defaults = dict(MACHINE_DEFAULTS)
    for k in MACHINE_DEFAULTS:
        if k in spec:
            defaults[k] = _pos(spec[k], file, f"machines.{k}", allow_zero=(k == "D"))
    notes: list[str] = []
    dyr = _dyr_records(spec, file, notes)
    over, over_bus = {}, {}
    for j, t in enumerate(spec.get("override", []) or []):
        if not isinstance(t, dict) or "bus" not in t:
            raise CaseError("each override needs a bus", file=file, field=f"machines.override[{j}]")
        check_keys(t, MACHINE_OVERRIDE_KEYS, file, f"machines.override[{j}]")
        vals = {k: _pos(t[k], file, f"machines.override[{j}].{k}", allow_zero=(k == "D"))
                for k in MACHINE_DEFAULTS if k in t}
        if "id" in t:
            over.setdefault((int(t["bus"]), str(t["id"]).strip()), {}).update(vals)
        else:
            over_bus.setdefault(int(t["bus"]), {}).update(vals)
    damping = spec.get("damping", "data")
    if damping not in ("data", "dampers"):
        raise CaseError("damping must be 'data' or 'dampers'", file=file,
                        field="machines.damping", value=damping)
    if damping == "dampers" and dyr is None:
        raise CaseError("damping = 'dampers' needs the damper data of a .dyr file (GENROU, "
                        "GENSAL, GENTPF, GENTPJ)", file=file, field="machines.damping",
                        value=damping)
    loads = spec.get("loads", "powerflow")
    if loads not in ("powerflow", "unity"):
        raise CaseError("loads must be 'powerflow' or 'unity'", file=file,
                        field="machines.loads", value=loads)
    keys = {(int(net.gen_bus[k]), net.generator_id(k)) for k in gens}
    for j, t in enumerate(spec.get("override", []) or []):
        b, i = int(t["bus"]), (str(t["id"]).strip() if "id" in t else None)
        if not any(kb == b and (i is None or ki == i) for kb, ki in keys):
            raise CaseError(f"no machine here (machines are (bus, id) {sorted(keys)})",
                            file=file, field=f"machines.override[{j}].bus", value=t["bus"])
    pf, idx = power_flow(case, gens)
    V = pf.V
    # machine injections: the bus injection plus the bus load, shared by P at a bus
    S_bus = pf.S + (net.Pd + 1j * net.Qd) / Sb
    new_bus, new_br, machines, angles, ids, parts = [], [], [], [], [], []
    next_bus = int(net.bus.max()) + 1
    for j, k in enumerate(gens):
        tb = int(net.gen_bus[k])
        b = idx[tb]
        same = [q for q in gens if int(net.gen_bus[q]) == tb]
        Ptot = sum(net.gen_Pg[q] for q in same)
        share = net.gen_Pg[k] / Ptot if Ptot else 1.0 / len(same)
        Sg = net.gen_Pg[k] / Sb + 1j * S_bus[b].imag * share
        if tb == case.slack.bus:           # a machine slack: its power is the power flow's
            Sg = S_bus[b] * share
        d, Sn = _machine_data(net, k, abs(Sg) * Sb, defaults, dyr, over_bus, over, notes, j + 1)
        xd = d["xd_p"] * Sb / Sn                          # on the system base
        E = V[b] + 1j * xd * np.conj(Sg / V[b])
        angles.append(float(np.angle(E)))
        ib = next_bus + j
        new_bus.append((ib, abs(V[b]), np.angle(V[b], deg=True)))
        new_br.append((ib, tb, xd * net.base_mva / Sb))   # branch data are on baseMVA
        ids.append(net.generator_id(k))
        parts.append((dyr.get((tb, ids[-1])) if dyr else None, Sn, V[b], Sg, tb))
        machines.append(GFM(name=f"SG{j + 1}", bus=ib, P=float(Sg.real),
                            U=float(abs(E)), J=float(2 * d["H"] * Sn / Sb),
                            D=float(d["D"] * Sn / Sb), kind="machine", mbase=float(Sn),
                            terminal=tb, xd_p=float(d["xd_p"]), machine_id=ids[-1],
                            mbase_data=float(net.gen_mbase[k])))
    if dyr is not None:
        for (b, i), rec in sorted(dyr.items()):
            if (b, i) not in keys:
                why = ("the slack, an infinite bus here (--slack machine makes it a machine)"
                       if b == case.slack.bus and case.slack.infinite else
                       "no in-service generator of the network data, or an inverter's bus")
                notes.append(f".dyr {rec['model']} of bus {b} id {i} not used: {why}")
    nb_new = len(new_bus)
    z = np.zeros(nb_new)
    ext = replace(
        net, bus=np.concatenate([net.bus, [b for b, _, _ in new_bus]]).astype(int),
        Pd=np.concatenate([net.Pd, z]), Qd=np.concatenate([net.Qd, z]),
        Gs=np.concatenate([net.Gs, z]), Bs=np.concatenate([net.Bs, z]),
        bus_type=np.concatenate([net.bus_type, np.full(nb_new, 2)]).astype(int),
        bus_Vm=np.concatenate([net.bus_Vm, [v for _, v, _ in new_bus]]),
        bus_Va=np.concatenate([net.bus_Va, [a for _, _, a in new_bus]]),
        f_bus=np.concatenate([net.f_bus, [f for f, _, _ in new_br]]).astype(int),
        t_bus=np.concatenate([net.t_bus, [t for _, t, _ in new_br]]).astype(int),
        r=np.concatenate([net.r, z]), x=np.concatenate([net.x, [x for _, _, x in new_br]]),
        b=np.concatenate([net.b, z]), tap=np.concatenate([net.tap, z]),
        shift_deg=np.concatenate([net.shift_deg, z]),
        status=np.concatenate([net.status, np.ones(nb_new)]).astype(int),
        sh_f=None if net.sh_f is None else np.concatenate([net.sh_f, z]),
        sh_t=None if net.sh_t is None else np.concatenate([net.sh_t, z]),
        ckt=net.circuits() + ("1",) * nb_new,
        load_Vm=(np.concatenate([np.abs(V), np.ones(nb_new)]) if loads == "powerflow"
                 else None))
    init = ([float(np.angle(V[idx[g.bus]])) for g in case.gfl]
            + [float(np.angle(V[idx[g.bus]])) for g in case.gfm] + angles)
    if not case.gfl and not case.gfm and not machines:
        raise CaseError("no inverter and no machine: nothing to assess", file=file,
                        field="machines")
    out = replace(case, network=ext, gfm=tuple(case.gfm) + tuple(machines),
                  init_delta=tuple(init))
    if damping == "dampers":
        out = _with_damper_damping(out, parts, spec, file, notes)
    return replace(out, notes=tuple(case.notes) + tuple(notes))


def _with_damper_damping(case: Case, parts, spec, file, notes) -> Case:
    """``case`` with each detailed machine's D raised by its damper windings' damping
    (docs/method.md C24, :mod:`energyfn.dampers`); ``parts``: per machine (record, S_n,
    V_t, S_g, terminal bus) from :func:`with_machines`, in the machines' order."""
    from .dampers import damper_coefficient, thevenin

    Sb, wb = case.base.S_base, case.base.omega_b
    ms = [g for g in case.gfm if g.kind == "machine"]
    used = [j for j, p in enumerate(parts) if p[0] is not None and "xd_pp" in p[0]]
    if not used:
        notes.append("damping = 'dampers': no machine has damper data (GENCLS only); D as in "
                     "the data")
        return case
    zth = thevenin(case, [parts[j][4] for j in used],
                   [1 / (1j * ms[j].xd_p * Sb / parts[j][1]) for j in used])
    new = {}
    for j, z in zip(used, zth):
        rec, Sn, Vt, Sg, tb = parts[j]
        g, s = ms[j], Sb / Sn                 # machine base -> system base: x * s
        who = f"{g.name} (bus {tb} id {g.machine_id}, {rec['model']})"
        if rec["xd_pp"] > g.xd_p or rec["xq_pp"] > rec["xq_p"]:
            raise CaseError(f"X''d = {rec['xd_pp']:g} above X'd = {g.xd_p:g} (or X''q above "
                            f"X'q = {rec['xq_p']:g}): no damper damping can be estimated; "
                            f"use --damping data or D=value", file=str(spec.get("dyr")),
                            field=f"{who} X''d", value=rec["xd_pp"])
        I = np.conj(Sg / Vt)
        Vth = Vt - z * I
        delta = float(np.angle((Vt + 1j * rec["xq"] * s * I) / Vth))
        Dd = damper_coefficient(abs(Vth), float(z.imag), delta, g.xd_p * s,
                                rec["xd_pp"] * s, rec["Td0pp"], rec["xq_p"] * s,
                                rec["xq_pp"] * s, rec["Tq0pp"])
        D_mach = wb * Dd * s                  # per p.u. speed, on the machine base
        how = (f"D = {g.D * s:.4g} (data) + {D_mach:.4g} (damper windings, C24: x_s = "
               f"{z.imag / s:.4g} p.u. on MBASE, V_s = {abs(Vth):.4f}, delta = "
               f"{np.degrees(delta):.1f} deg)")
        notes.append(f"{who}: {how}")
        new[g.name] = (g.D + wb * Dd, how)
    gfm = tuple(replace(g, D=float(new[g.name][0]), D_source=new[g.name][1])
                if g.name in new else g for g in case.gfm)
    return replace(case, gfm=gfm)


def damping_choice(opt: str | None, dyr: str | None, no_machines: bool):
    """(mode, value) of ``case new --damping``: mode 'none' (no machines), 'data',
    'dampers' or 'value'; the default is 'dampers' where a detailed .dyr record has D = 0."""
    import math

    from ..errors import ParameterError

    if no_machines:
        if opt is not None:
            raise ParameterError("--damping sets the machines' D, and --no-machines drops "
                                 "the machines")
        return "none", None
    if opt is None:
        if dyr is None:
            return "data", None
        from ..data.io.psse import read_dyr

        recs = read_dyr(dyr).values()
        return ("dampers" if any("xd_pp" in r and r["D"] == 0 for r in recs) else "data"), None
    if opt in ("data", "dampers"):
        if opt == "dampers" and dyr is None:
            raise ParameterError("--damping dampers needs the damper data of a --dyr file")
        return opt, None
    v = opt[2:].strip() if opt.upper().startswith("D=") else None
    try:
        x = float(v) if v else math.nan
    except ValueError:
        x = math.nan
    if not (math.isfinite(x) and x >= 0):
        raise ParameterError(f"--damping expects data, dampers or D=value with a value >= 0 "
                             f"(got {opt})")
    return "value", x


def damping_overrides(c: Case, mode: str, value) -> list[dict]:
    """One [[machines.override]] per machine with its D (machine base) and how it was
    obtained: the damper estimate of the trial case (``GFM.D_source``), or the value."""
    out = []
    for g in c.gfm:
        if g.kind != "machine":
            continue
        D = value if mode == "value" else g.D * c.base.S_base / g.mbase
        how = f"--damping D={value:g}" if mode == "value" else g.D_source
        if mode == "dampers" and not how:      # GENCLS or no .dyr record: D as in the data
            continue
        out.append({"bus": g.terminal, "id": g.machine_id, "D": float(D), "how": how})
    return out


def _dyr_records(spec: dict, file: str, notes: list | None = None) -> dict | None:
    """The machine records of the ``dyr`` file named in [machines], checked; None if none.
    What the file holds and how it is used (or why not) is appended to ``notes``."""
    if "dyr" not in spec:
        return None
    from pathlib import Path

    from ..data.io.psse import read_dyr

    path = Path(file).parent / str(spec["dyr"])
    if not path.is_file():
        raise CaseError("dyr file not found", file=file, field="machines.dyr",
                        value=str(spec["dyr"]))
    out = {}
    zero_ok = ("D", "Td0pp", "Tq0pp")          # no damping, no damper circuit
    for (b, i), d in read_dyr(path, notes).items():
        out[(b, i)] = {k: (v if k == "model" else
                           _pos(v, str(path), f"bus {b} id {i} {d['model']}."
                                f"{_PSSE_NAMES.get(k, k)}", allow_zero=(k in zero_ok)))
                       for k, v in d.items()}
    return out


_PSSE_NAMES = {"xd_p": "X'd", "xd_pp": "X''d", "xq_p": "X'q", "xq_pp": "X''q", "xq": "Xq",
               "Td0pp": "T''d0", "Tq0pp": "T''q0"}


def _machine_data(net, k, Sg_mva: float, defaults, dyr, over_bus, over_id, notes, num):
    """H, D, x'_d (on S_n) of generator k and its rating S_n (MVA): the [machines] defaults,
    then the .dyr record of (bus, id) (a GENCLS takes x'_d from the .raw's ZSORCE), then the
    overrides by bus, then by (bus, id); each assumption appended to ``notes``."""
    tb, gid = int(net.gen_bus[k]), net.generator_id(k)
    who = f"SG{num} (bus {tb} id {gid})"
    d = dict(defaults)
    if dyr is not None:
        rec = dyr.get((tb, gid))
        if rec is None:
            notes.append(f"{who}: no machine record in the .dyr file; the [machines] "
                         f"defaults H = {d['H']:g} s, D = {d['D']:g}, x'_d = {d['xd_p']:g} used")
        else:
            d.update({q: v for q, v in rec.items() if q in d})
            if "xd_p" not in rec:
                zx = net.gen_xsource[k] if net.gen_xsource is not None else None
                if zx is not None and zx > 0:
                    d["xd_p"] = float(zx)          # GENCLS: X'd is ZSORCE (ZX)
                else:
                    notes.append(f"{who}: GENCLS has no X'd and the network data no ZSORCE; "
                                 f"x'_d = {d['xd_p']:g} (the default) used")
    rec = dyr.get((tb, gid)) if dyr is not None else None
    d.update(over_bus.get(tb, {}))
    d.update(over_id.get((tb, gid), {}))
    if rec is not None and d["D"] != rec["D"]:
        notes.append(f"{who}: D = {d['D']:.6g} from [machines.override] (the .dyr "
                     f"{rec['model']} gives {rec['D']:g})")
    Sn = float(net.gen_mbase[k])
    if net.revision:          # PSS/E MBASE is the machine's rating: H and X'd are on it
        if Sg_mva > Sn * (1 + DATA_RTOL):
            notes.append(f"{who}: dispatch |S_g| = {Sg_mva:.1f} MVA exceeds MBASE = "
                         f"{Sn:g} MVA (kept)")
    elif Sg_mva / 0.9 > Sn:        # MATPOWER's mBase is often a 100 MVA placeholder
        notes.append(f"{who}: S_n raised from mBase = {Sn:g} to |S_g|/0.9 = "
                     f"{Sg_mva / 0.9:.1f} MVA (H and x'_d are taken on it)")
        Sn = Sg_mva / 0.9
    return d, Sn


def _pos(v, file, fieldname, allow_zero=False) -> float:
    from ..data.case import as_float

    x = as_float(v, file, fieldname)
    if x < 0 or (x == 0 and not allow_zero):
        raise CaseError("must be positive", file=file, field=fieldname, value=v)
    return x



def case_toml(network: str, gfm=(), gfl=(), *, name: str | None = None,
              machines: bool = True, slack: int | None = None, dyr: str | None = None,
              slack_kind: str = "infinite_bus", damping: str | None = None,
              overrides: list | None = None) -> str:
    """A complete, commented case file for a MATPOWER or PSS/E ``.raw`` network: inverters
    at the given buses with P, Q, U from the generator dispatch (the paper's gains), every
    other generator a classical machine (``machines``; their H, D, X'd from the PSS/E
    ``dyr`` file where given; ``damping`` the [machines] key of that name, ``overrides``
    tables {bus, id, D, how} written as [[machines.override]] with ``how`` as comment),
    faults left to the user (a slack-voltage sag is included)."""
    from pathlib import Path

    from ..data.io.matpower import read_network
    from ..data.io.toml import generator_dispatch, inverter_tables

    net = read_network(network)
    if dyr is not None and not machines:
        raise CaseError("a .dyr file gives machine data, and --no-machines drops the machines",
                        file=str(dyr), field="--dyr")
    if slack_kind not in ("infinite_bus", "machine"):
        raise CaseError("must be infinite_bus or machine", file=str(network), field="--slack",
                        value=slack_kind)
    if slack_kind == "machine" and not machines:
        raise CaseError("a machine slack needs the machines (drop --no-machines)",
                        file=str(network), field="--slack", value=slack_kind)
    if dyr is not None and not Path(dyr).is_file():
        raise CaseError("dyr file not found", file=str(dyr), field="--dyr")
    buses = set(net.bus.tolist())
    sl = slack if slack is not None else int(net.bus[np.flatnonzero(net.bus_type == 3)[0]])
    for b in (*gfm, *gfl):
        if b not in buses:
            raise CaseError("unknown bus", file=str(network), field="--gfm/--gfl", value=b)
        if b == sl:
            raise CaseError("the slack bus cannot hold an inverter", file=str(network),
                            field="--gfm/--gfl", value=b)
        if not generator_dispatch(net, b)[3]:
            raise CaseError("no in-service generator at this bus to replace by an inverter",
                            file=str(network), field="--gfm/--gfl", value=b)
    if set(gfm) & set(gfl):
        raise CaseError("a bus cannot hold a GFM and a GFL", file=str(network),
                        field="--gfm/--gfl", value=sorted(set(gfm) & set(gfl)))
    Sb = net.base_mva
    live = (net.gen_bus == sl) & (net.gen_status > 0)        # an off-line unit sets nothing
    stored = net.bus_Vm[net.index(sl)] if net.bus_Vm.size == net.n_bus else 1.0
    vs = float(net.gen_Vg[live][0]) if np.any(live) else float(stored or 1.0)

    # "_mixed" only where there are inverters: machines alone are not a mixed grid
    nm = name or Path(network).stem + ("_mixed" if gfm or gfl else "_machines")
    kind = "PSS/E" if net.revision else "MATPOWER"
    out = [f"# {nm}: {kind} network {Path(network).name} with {len(gfm)} GFM and {len(gfl)} "
           f"GFL inverters", f"# written by 'energyfn case new'; P, Q, U are the {kind} "
           "dispatch at each bus (buses without a generator get P = Q = 0, U = 1).",
           "# Gains: the PLL gains of the paper's Table I; VSG J = 1 s and D = 3 per p.u. of "
           "P (at least 0.1).", "", "[case]", f'name = "{nm}"',
           f'description = "{Path(network).name}: GFM at {list(gfm)}, GFL at {list(gfl)}"',
           f'network = "{Path(network).resolve()}"', "", "[base]", f"S_base = {Sb:g}",
           f"f = {net.f_base or 60.0:g}", ""]
    if slack_kind == "machine":
        out += ["[slack]                          # the power-flow reference, not a source:",
                'kind = "machine"                 # its generator is a classical machine too',
                f"bus = {sl}", f"U = {vs:g}", ""]
    else:
        out += ["[slack]                          # the infinite source",
                f"bus = {sl}", f"U = {vs:g}", ""]
    t_l, t_m = inverter_tables(net, gfm, gfl)
    for t in t_l:
        has = generator_dispatch(net, t["bus"])[3]
        out += ["[[gfl]]", f'name = "{t["name"]}"', f'bus = {t["bus"]}',
                f"P = {t['P']:.6g}{'' if has else '                        # no generator here'}",
                f"Q = {t['Q']:.6g}", f"KP = {t['KP']}", f"KI = {t['KI']}", ""]
    for t in t_m:
        out += ["[[gfm]]", f'name = "{t["name"]}"', f'bus = {t["bus"]}', f"P = {t['P']:.6g}",
                f"U = {t['U']:.6g}", f"J = {t['J']:.6g}", f"D = {t['D']:.6g}", ""]
    if machines:
        out += ["[machines]                       # every other generator: classical model"]
        if dyr is not None:
            out += [f'dyr = "{Path(dyr).resolve()}"   # H, D, X\'d per (bus, id)',
                    "# the defaults below serve machines without a .dyr record"]
        out += ["H = 4.0                          # s, on the machine's mBase",
                "D = 1.0", "xd_p = 0.25", 'loads = "powerflow"']
        if damping is not None:
            out += [f'damping = "{damping}"              # docs/method.md C24']
        out += [""]
        for t in overrides or []:
            out += [f"[[machines.override]]           # D: {t['how']}", f"bus = {t['bus']}",
                    f'id = "{t["id"]}"', f"D = {t['D']:.6g}", ""]
    if slack_kind != "machine":       # (a sag needs an infinite bus)
        out += ["[faults.ug_sag]", 'type = "slack_voltage"',
                'description = "Slack voltage drops to 0 at t = 0 and is restored at t_c"',
                "U_fault = 0.0", ""]
    return "\n".join(out)


def load_case(path_or_name, variant: str | None = None) -> Case:
    """Load and validate a TOML case (path, or a bundled name such as ``ieee14_mixed``),
    machines initialised from the AC power flow where the file has a ``[machines]`` table.

    Without ``variant`` the file's ``default_variant`` (if any) is *not* applied: the
    parameters are those written in the device tables."""
    return read_case(path_or_name, variant, machines=with_machines)
