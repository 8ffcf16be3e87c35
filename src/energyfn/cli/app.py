"""Command line: ``energyfn COMMAND CASE ...``. Heavy imports live inside the commands."""

from __future__ import annotations

import json
import math
import sys
from typing import List, Optional

import typer

from ..conventions import CRITERIA, DEFAULT_CRITERION, VALIDATE_CRITERIA, ENERGY_FUNCTION, ENERGY_KINDS, check_kind

app = typer.Typer(add_completion=True, no_args_is_help=True,
                  context_settings={"help_option_names": ["-h", "--help"]},
                  rich_markup_mode=None,
                  help="Transient stability of mixed GFL/GFM inverter grids by a local "
                       "energy function. CASE is a TOML path or a bundled case name "
                       "(energyfn cases lists them).")

VariantOpt = typer.Option(None, "--variant", metavar="NAME",
                          help="Named variant of the case (e.g. case2).")
SetOpt = typer.Option(None, "--set", "-s", metavar="KEY=VALUE",
                      help="Parameter override key=value, repeatable (gfm.D=10,10.5; gfl2.KI=30).")
JsonOpt = typer.Option(False, "--json", help="Print machine-readable JSON.")
GfmOpt = typer.Option("", "--gfm", metavar="BUSES",
                      help="With a bare MATPOWER CASE (.m): GFM inverter buses, e.g. 30,32.")
GflOpt = typer.Option("", "--gfl", metavar="BUSES",
                      help="With a bare MATPOWER CASE (.m): GFL inverter buses.")
EnergyOpt = typer.Option(None, "--energy", metavar="|".join(ENERGY_KINDS),
                         help=f"Energy function: paper (the paper's V, eqs. 21-24) or tef "
                              f"(transient energy function, ray approximation; docs/method.md "
                              f"C18) [default: {ENERGY_FUNCTION}].")


def _version(value: bool) -> None:
    if value:
        import casadi
        import numpy

        from ..version import __version__

        typer.echo(f"energyfn {__version__} (casadi {casadi.__version__}, numpy "
                   f"{numpy.__version__}, python {sys.version.split()[0]})")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the versions and exit."),
          verbose: bool = typer.Option(False, "--verbose", "-v",
                                       help="Also show energyfn's warnings as they happen."),
          quiet: bool = typer.Option(False, "--quiet", "-q",
                                     help="No progress display.")) -> None:
    """energyfn command line."""
    import warnings

    STATE["quiet"] = quiet
    STATE["verbose"] = verbose
    if not verbose:
        # energyfn's own warnings (e.g. a V_cr fallback) are printed as notes by every command
        warnings.filterwarnings("ignore", category=UserWarning, module=r"energyfn\..*")


STATE = {"quiet": False, "verbose": False}


def _fail(exc: Exception) -> None:
    typer.echo(f"energyfn: error: {exc}", err=True)
    raise typer.Exit(code=2)


def _workers_capped(workers: int) -> int:
    """--workers capped at the machine's cores, with a note: more CPU-bound worker
    processes than cores share them (no faster), each with its own copy of the model."""
    import os

    cores = os.cpu_count()
    if cores and workers > cores:
        typer.echo(f"note: --workers {workers} exceeds the {cores} cores of this machine: "
                   f"capped at {cores} (more workers would share the cores, each with its "
                   f"own copy of the model)", err=True)
        return cores
    return workers


def parse_sets(sets: Optional[List[str]]) -> dict:
    from ..data.case import parse_number
    from ..errors import ParameterError

    out = {}
    for s in sets or []:
        if "=" not in s:
            raise ParameterError(f"--set expects key=value, got {s!r}")
        k, v = s.split("=", 1)
        parts = [x for x in v.replace(";", ",").split(",") if x.strip()]
        try:
            vals = [parse_number(x) for x in parts]
        except ValueError:
            raise ParameterError(f"--set {k}: not a number in {v!r}") from None
        if not vals:
            raise ParameterError(f"--set {k}: no value")
        out[k.strip()] = vals[0] if len(vals) == 1 else vals
    return out


def load(case: str, variant: Optional[str], sets: Optional[List[str]], gfm: str = "",
         gfl: str = ""):
    """Load a case for the CLI: the named variant (or the file's default), then overrides.

    A bare MATPOWER file (``.m``) is turned into a case with inverters at ``--gfm/--gfl``
    and machines elsewhere, as ``energyfn case new`` would write it."""
    from ..errors import ParameterError
    from ..network.machines import load_case

    if case.endswith((".m", ".raw")):
        import tempfile
        from pathlib import Path

        from ..network.machines import case_toml

        text = case_toml(case, _buses(gfm), _buses(gfl))
        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / (Path(case).stem + "_mixed.toml")
            p.write_text(text)
            c = load_case(p)
    else:
        if gfm or gfl:
            raise ParameterError(f"--gfm/--gfl place inverters on a bare MATPOWER file; "
                                 f"{case} is a case file (edit its [[gfm]]/[[gfl]] tables)")
        c = load_case(case)
    name = variant or c.default_variant
    if name:
        c = c.variant(name)
    if sets:
        c = c.with_params(parse_sets(sets), _source="--set")
    return c


def _buses(text: str) -> list[int]:
    from ..errors import ParameterError

    try:
        return [int(v) for v in text.replace(";", ",").split(",") if v.strip()]
    except ValueError:
        raise ParameterError(f"--gfm/--gfl expect comma lists of bus numbers, got {text!r}") \
            from None


case_app = typer.Typer(no_args_is_help=True, help="Write case files.")
app.add_typer(case_app, name="case")


@case_app.command("new")
def case_new(network: str = typer.Argument(..., metavar="NETWORK",
                                           help="A MATPOWER .m or PSS/E .raw file."),
             dyr: Optional[str] = typer.Option(None, "--dyr",
                                               help="PSS/E dynamic data (GENCLS, GENROU, "
                                                    "GENSAL, GENTPJ, GENTPF): H, D, X'd per "
                                                    "machine; other records are listed as "
                                                    "ignored."),
             gfm: str = typer.Option("", "--gfm", help="Comma list of GFM buses."),
             gfl: str = typer.Option("", "--gfl", help="Comma list of GFL buses."),
             no_machines: bool = typer.Option(False, "--no-machines",
                                              help="Drop the other generators."),
             slack: str = typer.Option("infinite_bus", "--slack",
                                       metavar="infinite_bus|machine",
                                       help="The slack an infinite bus (the paper's setting), "
                                            "or a classical machine like the other "
                                            "generators (no infinite bus)."),
             damping: Optional[str] = typer.Option(
                 None, "--damping", metavar="data|dampers|D=value",
                 help="The machines' D: as in the .dyr (data), raised by the damper windings' "
                      "damping from X'd, X''d, T''d0, T''q0 (dampers, docs/method.md C24; the "
                      "default where a detailed .dyr record has D = 0), or one value for "
                      "every machine (D=value, p.u. on the machine base)."),
             out: str = typer.Option(..., "--out", help="The TOML file to write."),
             force: bool = typer.Option(False, "--force", help="Overwrite --out.")) -> None:
    """A complete, commented case file: inverters at the given buses (dispatch from the
    network data), every other generator a classical machine. Every assumption made reading
    the data is printed as a warning and recorded in the file."""
    from ..errors import EnergyfnError, ParameterError

    try:
        from ..network.machines import case_toml, damping_choice, damping_overrides
        from ..outputs import writable_file, write_text

        args = dict(network=network, gfm=_buses(gfm), gfl=_buses(gfl),
                    machines=not no_machines, dyr=dyr, slack_kind=slack)
        text = case_toml(**args)            # (checks the options against the data)
        mode, value = damping_choice(damping, dyr, no_machines)
        dest = writable_file(out)
        if dest.exists() and not force:
            raise ParameterError(f"--out {out} exists; pass --force to overwrite it")
        if mode == "dampers":
            text = case_toml(**args, damping="dampers")
        # it must load (power flow included) before anything is written at --out
        c = _trial_load(text, dest, out)
        extra = []
        if mode in ("dampers", "value"):
            over = damping_overrides(c, mode, value)
            text = case_toml(**args, overrides=over)
            c = _trial_load(text, dest, out)
        if mode != "none" and (dyr is not None or damping is not None):
            extra = [_damping_note(mode, value, damping is None, c)]
        notes = list(c.notes) + extra
        if notes:
            text = "\n".join(["# Assumptions made reading the data (energyfn case new):"]
                             + [f"#   - {n}" for n in notes] + ["", text])
        write_text(dest, text)
    except EnergyfnError as exc:
        _fail(exc)
        return
    n_sg = sum(g.kind == "machine" for g in c.gfm)
    for n in notes:
        typer.echo(f"warning: {n}", err=True)
    k = len(notes)
    typer.echo(f"wrote {out}: {c.n} GFL, {c.m - n_sg} GFM, {n_sg} machines"
               + (f" ({k} assumption{'s' if k != 1 else ''} recorded in the file)" if k else ""))


def _trial_load(text: str, dest, out: str):
    """The case of ``text`` loaded from a temporary copy named like ``dest``; an error
    names --out, never the temporary file."""
    import tempfile
    from pathlib import Path

    from ..errors import CaseError, EnergyfnError
    from ..network.machines import load_case

    with tempfile.TemporaryDirectory() as d:
        trial = Path(d) / dest.name
        trial.write_text(text)
        try:
            return load_case(trial)
        except EnergyfnError as exc:
            msg = str(exc).replace(str(trial), out).replace(d, str(Path(out).parent))
            raise CaseError(f"{msg} (in the case file case new would write)") from None


def _damping_note(mode: str, value, default: bool, c) -> str:
    n = sum(g.kind == "machine" for g in c.gfm)
    why = " (the default: a detailed .dyr record has D = 0)" if default and mode == "dampers" \
        else ""
    if mode == "dampers":
        return (f"damping: dampers{why}: each detailed machine's D is its .dyr D plus the "
                f"damping of its damper windings (docs/method.md C24), written per machine "
                f"in [[machines.override]]; --damping data keeps the .dyr D")
    if mode == "value":
        return f"damping: D = {value:g} (machine base) for all {n} machines (--damping)"
    zero = sum(g.kind == "machine" and g.D == 0 for g in c.gfm)
    return (f"damping: data: D as in the data" + (f"; {zero} of {n} machines have D = 0 "
            f"(undamped, docs/method.md C17)" if zero else ""))


def _finite(obj, path: str, found: list):
    """obj with every non-finite float replaced by null, its path recorded (JSON has no
    inf or NaN; a value that is not a number must not pass silently either)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        found.append(f"{path}: {obj}")
        return None
    if isinstance(obj, dict):
        return {k: _finite(v, f"{path}.{k}" if path else str(k), found) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v, f"{path}[{i}]", found) for i, v in enumerate(obj)]
    return obj


def _emit_json(obj) -> None:
    found: list[str] = []
    clean = _finite(obj, "", found)
    if found and isinstance(clean, dict):
        clean["non_finite"] = found          # where a value was inf/NaN, written as null
    typer.echo(json.dumps(clean, indent=2, allow_nan=False))


@app.command()
def cases(json_out: bool = JsonOpt) -> None:
    """List the bundled cases: devices, buses, faults and variants."""
    from ..data.io.toml import BUNDLED_CASES
    from ..network.machines import load_case

    rows = []
    for name in BUNDLED_CASES:
        c = load_case(name)
        n_sg = sum(g.kind == "machine" for g in c.gfm)
        rows.append({"name": name, "description": c.description, "n_gfl": c.n,
                     "n_gfm": c.m - n_sg, "n_sg": n_sg,
                     "buses": int(c.network.n_bus) - n_sg, "faults": sorted(c.faults),
                     "variants": sorted(c.variants)})
    if json_out:
        _emit_json(rows)
        return
    from ..present.report import print_cases

    print_cases(rows)


@app.command()
def info(case: str = typer.Argument(..., metavar="CASE", help="Case TOML path or bundled name."),
         variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        gfm: str = GfmOpt, gfl: str = GflOpt,
         json_out: bool = JsonOpt) -> None:
    """Devices with buses, parameters with values and units, variants and faults of a case."""
    from ..errors import EnergyfnError

    try:
        c = load(case, variant, set_, gfm, gfl)
    except EnergyfnError as exc:
        _fail(exc)
        return
    from ..present.report import case_info, print_info

    d = case_info(c)
    if json_out:
        _emit_json(d)
        return
    print_info(d)


@app.command()
def sep(case: str = typer.Argument(..., metavar="CASE", help="Case TOML path or bundled name."),
        variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        gfm: str = GfmOpt, gfl: str = GflOpt,
        json_out: bool = JsonOpt) -> None:
    """Pre-fault stable equilibrium point (SEP) and its small-signal spectrum."""
    from ..errors import EnergyfnError

    try:
        from ..analysis.equilibria import find_sep
        from ..model.model import build_model

        c = load(case, variant, set_, gfm, gfl)
        model = build_model(c)
        eq = find_sep(model)
    except EnergyfnError as exc:
        _fail(exc)
        return
    if json_out:
        _emit_json({"case": c.name, "variant": c.variant_name, "overrides": parse_sets(set_),
                    "states": eq.states,
                    "currents": eq.currents,
                    "eigenvalues": [[float(l.real), float(l.imag)] for l in eq.eigenvalues],
                    "stable": eq.stable})
        return
    from ..present.report import print_sep

    print_sep(c, eq)


@app.command()
def ueps(case: str = typer.Argument(..., metavar="CASE", help="Case TOML path or bundled name."),
         variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        gfm: str = GfmOpt, gfl: str = GflOpt,
         exhaustive: bool = typer.Option(False, "--exhaustive",
                                         help="Add a Sobol multistart over [-pi, pi)^N."),
         energy: Optional[str] = EnergyOpt,
         json_out: bool = JsonOpt) -> None:
    """Equilibria around the SEP: type, energy V, lambda_min of the Omega matrix."""
    from ..errors import EnergyfnError

    try:
        from ..analysis.critical import closest_uep, find_equilibria
        from ..analysis.energy import energy_function
        from ..model.model import build_model
        from ..analysis.equilibria import find_sep

        kind = check_kind(energy)
        c = load(case, variant, set_, gfm, gfl)
        model = build_model(c)
        s = find_sep(model)
        eqs = find_equilibria(model, s, exhaustive=exhaustive,
                              energy=energy_function(model, s, kind=kind))
        sel = closest_uep(eqs, s)
    except EnergyfnError as exc:
        _fail(exc)
        return
    if json_out:
        _emit_json({"case": c.name, "variant": c.variant_name, "overrides": parse_sets(set_),
                    "exhaustive": exhaustive, "energy_function": kind,
                    "selected": sel.as_dict() if sel else None,
                    "equilibria": [q.as_dict() for q in eqs]})
        return
    from ..present.report import print_equilibria

    print_equilibria(c, eqs, sel)


@app.command()
def vcr(case: str = typer.Argument(..., metavar="CASE", help="Case TOML path or bundled name."),
        variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        gfm: str = GfmOpt, gfl: str = GflOpt,
        criterion: str = typer.Option("uep", "--criterion",
                                      help="uep (closest-UEP candidate, the paper's tables), "
                                           "min (eq. 39 literally: the lower candidate), "
                                           "cuep (the controlling UEP of --fault), pebs "
                                           "(the potential energy at the exit point of "
                                           "--fault) or pebs-cuep (the smaller of those "
                                           "two)."),
        fault: Optional[str] = typer.Option(None, "--fault", "-f",
                                            help="A fault of the case: adds its controlling "
                                                 "UEP (criterion cuep)."),
        exhaustive: bool = typer.Option(False, "--exhaustive",
                                        help="Add a Sobol multistart to the UEP search "
                                             "(small systems)."),
        energy: Optional[str] = EnergyOpt,
        json_out: bool = JsonOpt) -> None:
    """Critical energy V_cr: the UEP and dOmega candidates (and the fault's controlling UEP)."""
    from ..errors import EnergyfnError, ParameterError

    try:
        from ..verdict.cct import resolve_fault
        from ..analysis.critical import critical_energy
        from ..analysis.energy import energy_function
        from ..analysis.equilibria import find_sep
        from ..model.model import build_model
        from ..simulation.scenario import scenario
        from ..simulation.simulate import Simulator
        from ..verdict.analysis import analyse_fault

        kind = check_kind(energy)
        c = load(case, variant, set_, gfm, gfl)
        model = build_model(c)
        fa = None
        if criterion in ("cuep", "pebs", "pebs-cuep") or fault:
            if not fault:
                raise ParameterError(f"criterion {criterion} needs --fault (it depends on "
                                     f"the fault)")
            sc = scenario(model, resolve_fault(model, fault))
            E = energy_function(model, sc.sep_post, kind=kind)
            ce = critical_energy(model, sc.sep_post, "min" if criterion == "min" else "uep",
                                 exhaustive=exhaustive, energy=E, boundary=True)
            fa = analyse_fault(Simulator(model), sc, E, criterion, critical=ce)
        else:
            s = find_sep(model)
            ce = critical_energy(model, s, criterion=criterion, exhaustive=exhaustive,
                                 boundary=True, energy=energy_function(model, s, kind=kind))
    except EnergyfnError as exc:
        _fail(exc)
        return
    if json_out:
        d = ce.to_dict(model.state_names)
        d = {"case": c.name, "variant": c.variant_name, "overrides": parse_sets(set_),
             "energy_function": kind, **d}
        if fa is not None:
            N = model.N
            cu = fa.cuep
            d.update(fault=fault, criterion=criterion, V_cr=fa.V_cr, V_cr_source=fa.source,
                     certified=fa.certified, messages=list(fa.messages),
                     V_cuep=cu.V if cu else None,
                     cuep=({k: float(v) for k, v in zip(model.state_names[:N], cu.eq.delta)}
                           if cu and cu.eq is not None else None),
                     cuep_type=int(cu.eq.type) if cu and cu.eq is not None else None)
        else:
            d["certified"] = ce.value is not None
        _emit_json(d)
        return
    from ..present.report import print_vcr

    print_vcr(c, ce, fa)


FaultOpt = typer.Option(..., "--fault", "-f", metavar="NAME",
                        help="Name of a fault defined in the case file.")


def _progress():
    """A transient rich progress display on stderr (disabled when stderr is not a TTY)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    prog = Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                    TimeElapsedColumn(), transient=True,
                    disable=STATE["quiet"] or not sys.stderr.isatty())
    return prog


@app.command()
def assess(case: str = typer.Argument(..., metavar="CASE", help="Case TOML path or bundled name."),
           fault: str = FaultOpt,
           tc: float = typer.Option(..., "--tc", help="Fault clearing time t_c (s)."),
           simulate: bool = typer.Option(False, "--simulate",
                                         help="Also simulate and report the outcome."),
           criterion: str = typer.Option(DEFAULT_CRITERION, "--criterion",
                                         help="cuep (the fault's controlling UEP), pebs (the "
                                              "potential energy at its exit point), uep "
                                              "(closest UEP inside Omega), min (eq. 39) or "
                                              "pebs-cuep (the smaller of pebs and cuep)."),
           confirm: str = typer.Option("auto", "--confirm",
                                       help="auto (confirm energy-stable verdicts by a "
                                            "certified post-fault simulation), always, never."),
           energy: Optional[str] = EnergyOpt,
           variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        gfm: str = GfmOpt, gfl: str = GflOpt,
           json_out: bool = JsonOpt) -> None:
    """Verdict after FAULT cleared at t_c: first exit, V(t_c), V_cr, mu, confirmation."""
    from ..errors import EnergyfnError

    try:
        from ..verdict.assess import assess as run
        from ..model.model import build_model

        c = load(case, variant, set_, gfm, gfl)
        a = run(build_model(c), fault, tc, simulate=simulate, criterion=criterion,
                confirm_mode=confirm, energy=energy)
    except EnergyfnError as exc:
        _fail(exc)
        return
    if json_out:
        _emit_json({"case": c.name, "variant": c.variant_name, "overrides": parse_sets(set_),
                    "fault": fault, **a.to_dict(),
                    "candidates": {
                        "V_uep": a.critical.V_uep if a.critical else None,
                        "V_boundary": a.critical.V_boundary if a.critical else None,
                        "V_cuep": a.analysis.cuep.V if a.analysis.cuep else None}})
        return
    from ..present.report import print_assessment

    print_assessment(c, fault, a)


@app.command()
def cct(case: str = typer.Argument(..., metavar="CASE", help="Case TOML path or bundled name."),
        fault: str = FaultOpt,
        method: str = typer.Option("both", "--method", help="simulation, energy or both."),
        tol: float = typer.Option(1e-3, "--tol", help="Bisection tolerance on t_c (s)."),
        criterion: str = typer.Option(DEFAULT_CRITERION, "--criterion",
                                      help="cuep, pebs, uep, min or pebs-cuep (energy CCT)."),
        confirm: bool = typer.Option(True, "--confirm/--no-confirm",
                                     help="Also the largest t_c below the energy CCT confirmed "
                                          "by a certified post-fault simulation."),
        energy: Optional[str] = EnergyOpt,
        variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        gfm: str = GfmOpt, gfl: str = GflOpt,
        json_out: bool = JsonOpt) -> None:
    """Critical clearing time by simulation (a search to 1 ms) and by energy, and their ratio."""
    from ..errors import EnergyfnError

    try:
        from ..verdict.cct import critical_clearing_time
        from ..model.model import build_model

        c = load(case, variant, set_, gfm, gfl)
        model = build_model(c)
        prog = _progress()
        with prog:
            task = prog.add_task("CCT search", total=None, info="")
            r = critical_clearing_time(model, fault, method, tol=tol, criterion=criterion,
                                       confirm=confirm, energy=energy,
                                       on_step=lambda tcv, ok: prog.update(
                                           task, info=f"t_c={tcv:.4f} {'stable' if ok else 'unstable'}"))
    except EnergyfnError as exc:
        _fail(exc)
        return
    if json_out:
        _emit_json({"case": c.name, "variant": c.variant_name, "overrides": parse_sets(set_),
                    "fault": fault, **r.to_dict()})
        return
    from ..present.report import print_cct

    print_cct(c, fault, r)


@app.command("simulate")
def simulate_cmd(case: str = typer.Argument(..., metavar="CASE", help="Case TOML path or bundled name."),
                 fault: str = FaultOpt,
                 tc: float = typer.Option(..., "--tc", help="Fault clearing time t_c (s)."),
                 t_end: float = typer.Option(30.0, "--t-end", help="Horizon (s)."),
                 formulation: str = typer.Option(
                     "auto", "--formulation", help="reduced (ODE 20), network (sparse full-"
                     "network DAE) or auto (network at scale where it is faster, method "
                     "Simulation)."),
                 pll: str = typer.Option("paper", "--pll", help="paper (eq. 10) or pi."),
                 rtol: Optional[float] = typer.Option(
                     None, "--rtol", help="IDAS relative tolerance [default: 1e-8 up to 50 "
                     "inverters, 1e-6 above]."),
                 atol: Optional[float] = typer.Option(
                     None, "--atol", help="IDAS absolute tolerance [default: 1e-10 up to 50 "
                     "inverters, 1e-8 above]."),
                 out: Optional[str] = typer.Option(None, "--out", help="Write the trajectory CSV."),
                 plot_path: Optional[str] = typer.Option(None, "--plot", help="Write a PNG figure."),
                 energy: Optional[str] = EnergyOpt,
                 variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        gfm: str = GfmOpt, gfl: str = GflOpt,
                 json_out: bool = JsonOpt) -> None:
    """Time-domain simulation of FAULT cleared at t_c (IDAS, exact switching)."""
    from ..errors import EnergyfnError

    try:
        from ..verdict.cct import resolve_fault
        from ..analysis.critical import critical_energy
        from ..model.model import build_model
        from ..simulation.scenario import scenario
        from ..simulation.simulate import Simulator

        from ..errors import ParameterError
        from ..outputs import writable_file
        from ..simulation.options import SimOptions, check_t_clear

        kind = check_kind(energy)
        check_t_clear(tc, "--tc")
        if not (math.isfinite(t_end) and t_end > tc):
            raise ParameterError(f"--t-end: t_end = {t_end:g} s must be finite and exceed "
                                 f"t_c = {tc:g} s (--tc)")
        for path in (out, plot_path):           # before the run, not after it
            if path:
                writable_file(path)
        c = load(case, variant, set_, gfm, gfl)
        model = build_model(c)
        # one sampling for the CSV and the figure (0.5 ms in the first chunk), whichever
        # is asked for: the CSV never depends on --plot
        opts = SimOptions(rtol=rtol, atol=atol, extend=1.0,      # --t-end means t_end
                          points_per_chunk=1000 if (plot_path or out) else 100)
        from ..analysis.energy import energy_function

        sim = Simulator(model, formulation, pll, opts)
        # a fault-and-trip without a stable post-fault SEP is run too (its outcome says so)
        sc = scenario(model, resolve_fault(model, fault), post_fault="any")
        try:
            E = energy_function(model, sc.sep_post, kind=kind) if sc.post_sep == "stable" \
                else None               # no SEP: no energy function
        except ParameterError:          # D = 0 with GFL: no energy analysis, the run works
            E = None
        # V, lambda_min, r_max along the run only for the CSV and the figure; the summary
        # needs V at t_c alone (one evaluation, not one per sample: 8 s at 393 devices)
        full = bool(plot_path or out) and E is not None
        tr = sim.run(sc, tc, t_end, with_energy=full, energy=E)
        V_tc = tr.V_clear if full else (
            E.V(tr.x_clear) if tr.reached_clear and E is not None else None)
        if out:                      # (before the figure: its energy analysis may fail)
            tr.to_csv(out)
        if plot_path:
            from ..present.plot import plot_trajectories
            from ..verdict.analysis import analyse_fault

            cands, uep = {}, None    # without an energy function: the states alone
            if E is not None:
                ce = critical_energy(model, sc.sep_post, energy=E, boundary=True)
                fa = analyse_fault(Simulator(model), sc, E, DEFAULT_CRITERION, critical=ce)
                cands = {f"V_cr ({DEFAULT_CRITERION})": fa.V_cr, "V_uep": ce.V_uep,
                         "V_boundary": ce.V_boundary}
                uep = fa.cuep.eq.delta if fa.cuep and fa.cuep.eq is not None else (
                    ce.uep.delta if ce.uep else None)
            plot_trajectories([tr], plot_path, candidates=cands, sep=sc.sep_post.delta,
                              uep=uep, title=f"{c.name}/{c.variant_name}: {fault}, t_c = {tc} s")
        import numpy as np

        from ..model.limits import peak_currents

        peaks = peak_currents(model, sc, tr) if tr.status == "success" else {}
        lim = tr.extra.get("limiter", {})
    except EnergyfnError as exc:
        _fail(exc)
        return
    summary = {"case": c.name, "variant": c.variant_name, "overrides": parse_sets(set_),
               "fault": fault, "t_clear": tc, "formulation": tr.formulation, "pll": pll,
               "energy_function": kind,
               "outcome": tr.outcome.value, "status": tr.status, "message": tr.message,
               "post_fault_sep": sc.post_sep,
               "max_angle_deg": float(np.degrees(np.abs(tr.x[:, :model.N]
                                                        - sc.sep_post.delta).max())),
               "t_end": float(tr.t[-1]), "V_tc": V_tc, "samples": int(tr.t.size),
               "csv": out, "plot": plot_path, "peak_current": peaks,
               "i_max": lim.get("i_max", {}), "limiter_active": lim.get("active", {})}
    if json_out:
        _emit_json(summary)
        return
    vtc = "n/a" if V_tc is None else f"{V_tc:.4f}"
    typer.echo(f"{c.name}/{c.variant_name}: {fault} cleared at {tc} s -> {tr.outcome.value} "
               f"({tr.message}); V(t_c) = {vtc}; {tr.t.size} samples to "
               f"t = {tr.t[-1]:.3f} s" + (f"; CSV {out}" if out else "")
               + (f"; figure {plot_path}" if plot_path else ""))
    gfl_names = {g.name for g in c.gfl}
    for name, spans in summary["limiter_active"].items():
        when = ", ".join(f"{a:.4g}-{b:.4g} s" for a, b in spans) or "never"
        what = "ride-through" if name in gfl_names else "current limit"
        typer.echo(f"  {name}: {what} (i_max {summary['i_max'][name]:g} p.u.) active {when}; "
                   f"peak |i| = {peaks[name]:.4g} p.u.")


def _sep(model):
    from ..analysis.equilibria import find_sep

    return find_sep(model)


@app.command()
def validate(case: str = typer.Argument(..., metavar="CASE", help="Case TOML path or bundled name."),
             faults: str = typer.Option(..., "--faults", help="Comma list of fault names."),
             tc_range: str = typer.Option("0.02:0.14:0.005", "--tc-range",
                                          help="a:b:step or a comma list of t_c (s)."),
             criteria: str = typer.Option(",".join(VALIDATE_CRITERIA), "--criteria",
                                          help="Comma list of criteria (cuep, pebs, uep, min; "
                                               "also pebs-cuep)."),
             energy: Optional[str] = EnergyOpt,
             variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        gfm: str = GfmOpt, gfl: str = GflOpt,
             json_out: bool = JsonOpt) -> None:
    """Every criterion's verdict (first exit) and the default confirmed verdict beside the
    simulated outcome, for faults x t_c: counts and energy CCT / simulated CCT."""
    from ..errors import EnergyfnError

    try:
        from ..model.model import build_model
        from ..workflows.validate import parse_range, validate as run

        c = load(case, variant, set_, gfm, gfl)
        model = build_model(c)
        tcs = parse_range(tc_range)
        from ..simulation.options import check_t_clear

        for t in tcs:                   # before any fault-on run (bounded: T_CLEAR_MAX)
            check_t_clear(t, "--tc-range: t_c")
        names = [f.strip() for f in faults.split(",") if f.strip()]
        if not names:
            from ..errors import ParameterError

            raise ParameterError(f"--faults: no fault named in {faults!r}; the case defines "
                                 f"{', '.join(sorted(c.faults)) or 'none'}")
        prog = _progress()
        with prog:
            task = prog.add_task("simulating", total=len(names) * len(tcs), info="")
            crits = [x.strip() for x in criteria.split(",") if x.strip()]
            v = run(model, names, tcs, criteria=crits, energy=energy, on_step=lambda f, tcv: prog.update(
                task, advance=1, info=f"{f} t_c={tcv:.3f}"))
    except EnergyfnError as exc:
        _fail(exc)
        return
    if json_out:
        _emit_json({"case": c.name, "variant": c.variant_name, "overrides": parse_sets(set_),
                    "faults": names, "t_clear": [float(t) for t in tcs], **v.to_dict()})
        return
    from ..present.report import print_validation

    print_validation(c, v)


@app.command()
def screen(case: str = typer.Argument(..., metavar="CASE", help="Case TOML path or bundled name."),
           contingencies: str = typer.Option("bus-faults", "--contingencies",
                                             help="bus-faults, line-trips (fault-and-trip at "
                                                  "both ends of every line) or fault names."),
           tc: Optional[float] = typer.Option(
               None, "--tc", help="Clearing time (s): rank by (t_exit - t_c)/t_c, the time "
               "margin to the first exit of the fault-on trajectory (the energy CCT t_exit; "
               "at most 0 where the confirmation finds a slip); --method simulation: by "
               "(360 - d)/(360 + d), d the largest angle excursion in degrees."),
           cct_mode: bool = typer.Option(
               False, "--cct", help="Rank by the confirmed CCT (the largest t_c below the "
               "energy CCT that a certified post-fault simulation confirms); --method "
               "simulation: by the simulated CCT."),
           confirm: int = typer.Option(0, "--confirm", min=0,
                                       help="Simulate the N least secure (and every "
                                            "uncertified) contingency, by the run the "
                                            "simulated CCT judges a clearing time by."),
           workers: int = typer.Option(1, "--workers", min=1,
                                       help="Dask LocalCluster workers (1: in-process; capped "
                                            "at the machine's cores, with a note)."),
           scheduler: Optional[str] = typer.Option(None, "--scheduler",
                                                   help="Address of an existing dask "
                                                        "scheduler (tcp://host:port)."),
           out: str = typer.Option(..., "--out", help="Output folder (results.sqlite, "
                                                      "ranking.csv, margins.png)."),
           resume: bool = typer.Option(False, "--resume", help="Continue a stored screen."),
           prove: bool = typer.Option(False, "--prove",
                                      help="At --tc, prove every energy-stable row by a "
                                           "certified post-fault run (as assess does) "
                                           "instead of the margin rule: stable without a "
                                           "simulation only where the energy margin is "
                                           "above the calibrated kappa (docs/method.md "
                                           "C25)."),
           sample: Optional[int] = typer.Option(None, "--sample", min=1,
                                                help="A seeded sample of N buses "
                                                     "(bus-faults) or N lines (line-trips, "
                                                     "each faulted at both ends)."),
           seed: int = typer.Option(0, "--seed", help="Seed of --sample."),
           criterion: str = typer.Option(DEFAULT_CRITERION, "--criterion",
                                         help="cuep, pebs, uep, min or pebs-cuep."),
           energy: Optional[str] = EnergyOpt,
           method: str = typer.Option("energy", "--method", metavar="energy|simulation",
                                      help="energy (margins by the energy function, "
                                           "confirmed) or simulation (every contingency "
                                           "simulated, ranked by its angle excursion at "
                                           "--tc or its simulated CCT)."),
           variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        gfm: str = GfmOpt, gfl: str = GflOpt,
           json_out: bool = JsonOpt) -> None:
    """Screen a contingency list: energy margins ranked, the least secure simulated (or
    every contingency simulated: --method simulation)."""
    from ..errors import EnergyfnError, ParameterError

    try:
        if (tc is None) == (not cct_mode):
            raise ParameterError("give exactly one of --tc T or --cct")
        if tc is not None:
            from ..simulation.options import check_t_clear

            check_t_clear(tc, "--tc")
        if not scheduler:               # (a given scheduler's workers are its own)
            workers = _workers_capped(workers)
        if workers > 1 or scheduler:
            try:
                import dask.distributed  # noqa: F401
            except ImportError:
                raise ParameterError("--workers/--scheduler need the distributed extra: "
                                     "pip install 'energyfn[distributed]'") from None
        from ..workflows.screen import screen as run

        c = load(case, variant, set_, gfm, gfl)
        prog = _progress()
        with prog:
            task = prog.add_task("screening", total=None, info="")
            r = run(c, contingencies, out, t_clear=tc, criterion=criterion, confirm=confirm,
                    energy=energy, sample=sample, seed=seed, method=method, prove=prove,
                    workers=workers, scheduler=scheduler, resume=resume,
                    on_progress=lambda ph, k, n: prog.update(task, completed=k, total=n,
                                                             info=ph))
        try:
            from ..present.plot import plot_margins

            plot_margins(r.ranking, f"{out}/margins.png",
                         title=f"{c.name}/{c.variant_name}: {contingencies}"
                               + (f", t_c = {tc} s" if tc is not None else
                                  ", simulated CCT" if method == "simulation" else
                                  ", energy CCT"), method=method)
        except EnergyfnError as exc:      # no matplotlib: everything else is written
            typer.echo(f"note: no figure ({exc})", err=True)
    except EnergyfnError as exc:
        _fail(exc)
        return
    if json_out:
        _emit_json({"case": c.name, "variant": c.variant_name, "overrides": parse_sets(set_),
                    "contingencies": contingencies, "t_clear": tc,
                    "criterion": criterion if method == "energy" else None, **r.to_dict()})
        return
    from ..present.report import print_screen

    print_screen(c, r, tc)


@app.command()
def check(case: str = typer.Argument(..., metavar="CASE", help="Case TOML path or bundled name."),
          variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        gfm: str = GfmOpt, gfl: str = GflOpt,
          points: int = typer.Option(100, "--points", min=1, max=100000,
                                     help="Number of check points (SEP, UEPs, trajectory, "
                                          "random states)."),
          fault: Optional[str] = typer.Option(None, "--fault", "-f",
                                              help="Also check points of this fault's "
                                                   "trajectory (default: the first fault)."),
          json_out: bool = JsonOpt) -> None:
    """SymPy derivation of the expanded model, V and V-dot checked against CasADi."""
    from ..errors import EnergyfnError

    try:
        from ..workflows.checks import check as run
        from ..model.model import build_model

        c = load(case, variant, set_, gfm, gfl)
        model = build_model(c)
        fname = fault or (next(iter(c.faults)) if c.faults else None)
        r = run(model, points=points, fault=fname)
    except EnergyfnError as exc:
        _fail(exc)
        return
    if json_out:
        _emit_json({"case": c.name, "variant": c.variant_name, "overrides": parse_sets(set_),
                    "fault": fname, **r.to_dict()})
    else:
        from ..present.report import print_check

        print_check(c, r)
    if not r.passed:
        raise typer.Exit(code=1)


@app.command()
def study(which: str = typer.Argument("paper", help="Which study: paper."),
          out: str = typer.Option("study", "--out", help="Output directory.")) -> None:
    """Reproduce the paper's Section IV: report.md with tables and PNG figures."""
    from ..errors import EnergyfnError

    if which != "paper":
        _fail(EnergyfnError(f"unknown study {which!r}; available: paper"))
    try:
        import matplotlib  # noqa: F401  (checked before any work starts)
    except ImportError:
        _fail(EnergyfnError("study paper draws figures: pip install 'energyfn[plot]'"))
    try:
        from ..present.study import paper_study

        prog = _progress()
        with prog:
            task = prog.add_task("study", total=None, info="")
            path = paper_study(out, progress=lambda s: prog.update(task, info=s))
    except EnergyfnError as exc:
        _fail(exc)
        return
    typer.echo(f"wrote {path}")


@app.command("sensitivity")
def sensitivity_cmd(case: str = typer.Argument(..., metavar="CASE", help="Case TOML path or bundled name."),
                    fault: str = FaultOpt,
                    tc: float = typer.Option(..., "--tc", help="Fault clearing time t_c (s)."),
                    params: str = typer.Option("gfm.D,gfl.KP", "--params",
                                               help="Comma list of parameter keys."),
                    criterion: str = typer.Option(DEFAULT_CRITERION, "--criterion",
                                                  help="pebs-cuep, pebs, cuep or uep: the "
                                                       "criterion of the verdict "
                                                       "differentiated (as assess)."),
                    energy: Optional[str] = EnergyOpt,
                    variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        gfm: str = GfmOpt, gfl: str = GflOpt,
                    json_out: bool = JsonOpt) -> None:
    """Exact d mu/dp, dV_cr/dp, dV(t_c)/dp and d(energy CCT)/dp of assess's energy verdict
    (IFT + IDAS/CVODES sensitivities; docs/method.md C26)."""
    from ..errors import EnergyfnError

    try:
        from ..model.model import build_model
        from ..design.sensitivity import sensitivity

        from ..simulation.options import check_t_clear

        check_t_clear(tc, "--tc")
        c = load(case, variant, set_, gfm, gfl)
        s = sensitivity(build_model(c), fault, tc, [p.strip() for p in params.split(",")],
                        criterion=criterion, energy=energy)
    except EnergyfnError as exc:
        _fail(exc)
        return
    if json_out:
        _emit_json({"case": c.name, "variant": c.variant_name, "overrides": parse_sets(set_),
                    "fault": fault, "t_clear": tc, "params": params, **s.to_dict()})
        return
    from ..present.report import print_sensitivity

    print_sensitivity(c, fault, tc, s)


@app.command("optimize")
def optimize_cmd(case: str = typer.Argument(..., metavar="CASE", help="Case TOML path or bundled name."),
                 objective: str = typer.Option(..., "--objective",
                                               help="max-mu, max-cct, min-damping or max-margin."),
                 fault: Optional[List[str]] = typer.Option(None, "--fault", "-f",
                                                           help="Fault name (repeatable)."),
                 from_screen: Optional[str] = typer.Option(
                     None, "--from-screen", metavar="DIR",
                     help="The --worst least secure rows of the screen stored in DIR as the "
                          "faults; the optimised grid is re-screened the same way."),
                 worst: int = typer.Option(5, "--worst", min=1,
                                           help="With --from-screen: how many rows."),
                 tc: Optional[float] = typer.Option(None, "--tc", help="t_c for mu (s)."),
                 vary: str = typer.Option("gfm.D", "--vary",
                                          help="Comma list of parameter keys (gfm.*, gfl.* "
                                               "the inverters; sg.H, sg.D the machines)."),
                 bounds: Optional[List[str]] = typer.Option(None, "--bounds",
                                                            help="key=lo:hi, repeatable."),
                 constraint: Optional[List[str]] = typer.Option(
                     None, "--constraint", help="pll-bound or mu>=X (at --tc, every "
                                                "fault), repeatable."),
                 mu_min: float = typer.Option(0.1, "--mu-min", help="For min-damping."),
                 criterion: Optional[str] = typer.Option(
                     None, "--criterion", help="The verdict's criterion (default: as "
                                               "assess; --energy paper: uep)."),
                 energy: Optional[str] = EnergyOpt,
                 workers: int = typer.Option(1, "--workers", min=1,
                                             help="Workers of the re-screen."),
                 no_verify: bool = typer.Option(False, "--no-verify",
                                                help="Skip the before/after simulations."),
                 variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        gfm: str = GfmOpt, gfl: str = GflOpt,
                 json_out: bool = JsonOpt) -> None:
    """Tune GFM damping, PLL gains (and machines' H, D) for the worst energy CCT or mu over a
    set of faults; verified by simulation before and after (docs/optimization.md)."""
    from ..errors import EnergyfnError

    try:
        from ..model.model import build_model
        from ..design.optimize import optimize, parse_bounds_text
        from ..simulation.options import check_t_clear

        if tc is not None:
            check_t_clear(tc, "--tc")
        c = load(case, variant, set_, gfm, gfl)
        stored = _stored_screen(from_screen, c, fault)
        faults = stored.worst(worst) if stored else (fault or ["ug_sag"])
        prog = _progress()
        with prog:
            task = prog.add_task("optimisation + verification", total=None, info="")
            r = optimize(build_model(c), objective, vary=[v.strip() for v in vary.split(",")],
                         bounds=parse_bounds_text(bounds), faults=faults,
                         t_clear=tc, constraints=constraint or (), mu_min=mu_min,
                         verify=not no_verify, energy=energy, criterion=criterion)
            again = _rescreen(c, r, stored, faults, workers) if stored and not no_verify \
                else None
            prog.update(task, info="done")
    except EnergyfnError as exc:
        _fail(exc)
        return
    if json_out:
        d = r.to_dict()
        _emit_json({"case": c.name, "variant": c.variant_name, "overrides": parse_sets(set_),
                    "energy_function": r.energy_function,
                    "objective_name": objective, "vary": vary, "faults": faults,
                    "t_clear": tc, "constraints": list(constraint or ()),
                    "criterion": r.criterion, "solver": r.solver,
                    **{k: d[k] for k in ("status", "objective", "params", "before", "after",
                                         "iterations", "history", "kkt", "message",
                                         "verification")}, "rescreen": again})
        return
    from ..present.report import print_optimize

    print_optimize(c, objective, r, again)


def _stored_screen(folder: str | None, c, fault):
    """The screen in ``folder`` (``--from-screen``), checked against the case; None without."""
    if folder is None:
        return None
    from ..errors import ParameterError
    from ..workflows.screen import read_screen

    if fault:
        raise ParameterError("give the faults by --fault or by --from-screen, not both")
    st = read_screen(folder)
    if st.case != c.name or (st.variant or None) != (c.variant_name or None):
        raise ParameterError(f"{folder}: a screen of {st.case}/{st.variant}, not of "
                             f"{c.name}/{c.variant_name}")
    if st.params is not None and st.params != c.param_values():
        odd = sorted(k for k in set(st.params) | set(c.param_values())
                     if st.params.get(k) != c.param_values().get(k))
        raise ParameterError(f"{folder}: a screen of other parameter values ({', '.join(odd[:4])}"
                             f"{', ...' if len(odd) > 4 else ''}): give the same --set")
    return st


def _rescreen(c, r, stored, faults, workers: int) -> dict:
    """The optimised grid screened as the stored screen was (same list, method, t_c): its
    least secure rows, each marked whether it was among the optimised faults."""
    import tempfile
    from pathlib import Path

    from ..workflows.screen import screen

    after = c.with_params(r.params)
    with tempfile.TemporaryDirectory() as tmp:
        res = screen(after, stored.contingencies, Path(tmp) / "rescreen",
                     t_clear=stored.t_clear, method=stored.method, sample=stored.sample,
                     seed=stored.seed, workers=workers, criterion=stored.criterion,
                     energy=stored.energy)
        rows = [dict(x) for x in res.ranking.rows[:len(faults)]]
    return {"contingencies": stored.contingencies, "method": stored.method,
            "rows": [{"contingency": x["contingency"], "margin": x.get("margin"),
                      "cct_simulation": x.get("cct_simulation"),
                      "cct_confirmed": x.get("cct_confirmed"),
                      "cct_energy": x.get("cct_energy"),
                      "in_set": x["contingency"] in set(faults)} for x in rows]}


def main() -> None:
    """The ``energyfn`` command: the typer app, with failures to write the output itself
    (stdout closed, /dev/full) reported as one line and exit status 2."""
    if sys.stdout is None:                   # started with stdout closed (>&-)
        _stdout_failed(OSError("standard output is closed"))
    try:
        app(prog_name="energyfn")
    except SystemExit:
        _flush_or_fail()
        raise
    except OSError as exc:
        _stdout_failed(exc)


def _flush_or_fail() -> None:
    try:
        sys.stdout.flush()
    except (BrokenPipeError, OSError) as exc:
        _stdout_failed(exc)


def _stdout_failed(exc: OSError) -> None:
    import os

    # stdout is unusable: point it at /dev/null so the interpreter's final flush is quiet
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass
    try:
        sys.stderr.write(f"energyfn: error: cannot write the output: "
                         f"{getattr(exc, 'strerror', None) or exc}\n")
    except OSError:
        pass
    sys.exit(2)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
