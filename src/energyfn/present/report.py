"""Readable terminal tables (rich) for the CLI."""

from __future__ import annotations

import math

import numpy as np

from ..verdict.status import verdict_words


def md_table(header, rows) -> str:
    """A Markdown table."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _esc(text) -> str:
    """A message as plain text for rich: square brackets (``[machines.override]``) are data,
    not markup."""
    from rich.markup import escape

    return escape(str(text))


def _console():
    """A rich console; when stdout is not a terminal (a pipe, a file) lines are never wrapped
    or cut, so grep and column tools see whole rows."""
    import sys

    from rich.console import Console

    return Console() if sys.stdout.isatty() else Console(width=400, soft_wrap=True)


def print_sep(case, eq) -> None:
    from rich.table import Table

    con = _console()
    con.print(f"[bold]{case.name}[/bold] variant [bold]{case.variant_name}[/bold]: "
              f"SEP in {eq.iterations} Newton iterations, residual {eq.residual:.2e}, "
              + ("[green]small-signal stable[/green]" if eq.stable else "[red]UNSTABLE[/red]"))
    t = Table("state", "value", title="Stable equilibrium")
    for k, v in eq.states.items():
        t.add_row(k, f"{v:+.6f}")
    for k, v in eq.currents.items():
        t.add_row(k, f"{v:+.6f}")
    con.print(t)
    t = Table("eigenvalue", "damping ratio", "freq (Hz)", title="Small-signal modes")
    for lam, z in sorted(zip(eq.eigenvalues, eq.damping_ratios), key=lambda q: q[0].real):
        t.add_row(f"{lam.real:+.4f} {lam.imag:+.4f}j", f"{z:.4f}", f"{abs(lam.imag) / 2 / np.pi:.3f}")
    con.print(t)


def print_equilibria(case, eqs, selected) -> None:
    from rich.table import Table

    con = _console()
    N = len(eqs[0].eq.state_names) // 2 if eqs else 0
    names = eqs[0].eq.state_names[:N] if eqs else ()
    t = Table(*[k.replace("delta_", "δ") for k in names], "type", "V", "λmin(M)", "in Ω", "",
              title=f"{case.name} / {case.variant_name}: {len(eqs)} equilibria")
    for q in eqs:
        mark = "selected UEP" if selected is not None and q is selected else (
            "SEP" if q.type == 0 else "")
        lam = "inf" if not np.isfinite(q.lambda_min) else f"{q.lambda_min:+.3f}"
        t.add_row(*[f"{v:+.4f}" for v in q.delta], str(q.type) if q.type >= 0 else "-", f"{q.V:.4f}", lam,
                  "yes" if q.in_omega else "no", mark)
    con.print(t)


def print_vcr(case, ce, fa=None) -> None:
    from rich.table import Table

    con = _console()
    t = Table("quantity", "value", title=f"{case.name} / {case.variant_name}: critical energy")
    fmt = lambda v: "n/a" if v is None else f"{v:.4f}"  # noqa: E731
    t.add_row("V_cr (fault-independent criterion)", fmt(ce.value))
    t.add_row("criterion", ce.criterion)
    t.add_row("energy function", str(ce.energy_function))
    t.add_row("V_uep (closest UEP candidate)", fmt(ce.V_uep))
    if ce.uep is not None:
        t.add_row("UEP angles", ", ".join(f"{v:+.4f}" for v in ce.uep.delta))
        t.add_row("UEP type", str(ce.uep.type))
    t.add_row("V_boundary (min over dOmega)", fmt(ce.V_boundary))
    if ce.boundary_point is not None:
        t.add_row("boundary point", ", ".join(f"{v:+.4f}" for v in ce.boundary_point))
    if ce.boundary is not None:
        t.add_row("boundary certificate", ce.boundary.certificate)
    t.add_row("active (lower) candidate", str(ce.active))
    if fa is not None:
        cu = fa.cuep
        t.add_row("V_cuep (controlling UEP of the fault)", fmt(cu.V if cu else None))
        if cu is not None and cu.eq is not None:
            t.add_row("CUEP angles", ", ".join(f"{v:+.4f}" for v in cu.eq.delta))
            t.add_row("CUEP type", str(cu.eq.type))
        t.add_row(f"V_cr for the fault ({fa.criterion})", fmt(fa.V_cr))
    con.print(t)
    if ce.value is None and fa is None:
        con.print("[yellow]note:[/yellow] uncertified: no positive V_cr for this criterion")
    elif ce.active == "boundary" and ce.criterion == "uep" and fa is None:
        con.print("[yellow]note:[/yellow] the dOmega candidate is lower than the UEP candidate; "
                  "criterion 'uep' uses the UEP candidate as the paper's tables do, "
                  "'min' would use the lower one (docs/method.md C7)", soft_wrap=True)
    for m in (fa.messages if fa is not None else ce.messages):
        con.print(f"[yellow]note:[/yellow] {_esc(m)}", soft_wrap=True)


def print_assessment(case, fault_name, a) -> None:
    con = _console()
    fmt = lambda v: "n/a" if v is None else f"{v:.4f}"  # noqa: E731
    color = {"stable": "green", "unstable": "red"}.get(a.predicted, "yellow")
    shown = verdict_words(a.predicted)
    con.print(f"[bold]{case.name}[/bold]/{case.variant_name}: fault [bold]{fault_name}[/bold] "
              f"cleared at t_c = {a.t_clear} s")
    src = f"{a.criterion}, {a.source}" if a.source and a.source != a.criterion else a.criterion
    src += f"; energy {a.energy_function}"
    mu = fmt(a.mu) if a.mu is not None or a.t_exit is None or a.t_exit > a.t_clear else \
        f"n/a (exited at {a.t_exit:.4f} s)"
    at = "t_c" if a.t_capped is None else f"{a.t_capped:.4g} s, capped"
    con.print(f"  V({at}) = {fmt(a.V_tc)}   max V on [0, {at}] = {fmt(a.V_max)}   "
              f"V_cr = {fmt(a.V_cr)} ({src})   mu = {mu}", soft_wrap=True)
    ex = "none found" if a.t_exit is None else f"{a.t_exit:.4f} s ({a.exit_reason})"
    con.print(f"  first exit (energy CCT): {ex}   energy verdict: "
              f"{verdict_words(a.energy_verdict)}",
              soft_wrap=True)
    con.print(f"  verdict: [{color}]{shown}[/{color}]   basis: {a.basis}", soft_wrap=True)
    if a.simulated is not None:
        con.print(f"  simulated (IDAS, 30 s): [bold]{a.simulated}[/bold]", soft_wrap=True)
    for m in a.messages:
        con.print(f"  [yellow]note:[/yellow] {_esc(m)}", soft_wrap=True)


def print_cct(case, fault_name, r) -> None:
    con = _console()
    fmt = lambda v: "n/a" if v is None else f"{v:.4f} s"  # noqa: E731
    con.print(f"[bold]{case.name}[/bold]/{case.variant_name}: CCT of [bold]{fault_name}[/bold]")
    con.print(f"  by simulation (search): {fmt(r.cct_simulation)}   ({r.simulations} "
              f"simulations)", soft_wrap=True)
    if r.criterion:
        vc = "n/a (uncertified)" if r.V_cr is None else f"{r.V_cr:.4f} ({r.V_cr_source})"
        # no exit up to t_max, confirmed there: the CCT is above it
        conf = (">= " if r.above_t_max else "") + fmt(r.cct_confirmed)
        con.print(f"  by energy ({r.energy_function} {r.criterion}, first exit: "
                  f"{r.exit_reason or 'none found'}): "
                  f"{fmt(r.cct_energy)}   V_cr = {vc}   confirmed: {conf}   "
                  f"ratio energy/simulation: {'n/a' if r.ratio is None else f'{r.ratio:.3f}'}",
                  soft_wrap=True)
    for m in r.messages:
        con.print(f"  [yellow]note:[/yellow] {_esc(m)}", soft_wrap=True)


def print_validation(case, v) -> None:
    from rich.table import Table

    con = _console()
    t = Table("fault", "verdict", "V_cr", "true stable", "FALSE STABLE", "conservative",
              "true unstable", "uncertified", "energy/sim CCT",
              title=f"{case.name}/{case.variant_name}: verdicts vs simulation")
    for f, byc in v.counts.items():
        sim = v.cct.get(f, {}).get("simulation")
        for c, cnt in byc.items():
            fs = cnt["false_stable"]
            vc = v.V_cr[f].get(c.split("+")[0])
            ce = v.cct.get(f, {}).get(c)
            t.add_row(f, c, "n/a" if vc is None else f"{vc:.4f}", str(cnt["true_stable"]),
                      f"[bold red]{fs}[/bold red]" if fs else "0", str(cnt["conservative"]),
                      str(cnt["true_unstable"]), str(cnt["uncertified"]),
                      f"{ce / sim:.3f}" if (ce is not None and sim) else "n/a")
    con.print(t)
    for f, d in v.messages.items():
        for c, msgs in d.items():
            for m in msgs:
                con.print(f"[yellow]note:[/yellow] {f}/{c}: {_esc(m)}", soft_wrap=True)


def print_sensitivity(case, fault_name, tc, s) -> None:
    from rich.table import Table

    con = _console()
    con.print(f"[bold]{case.name}[/bold]/{case.variant_name}: {fault_name} at t_c = {tc} s: "
              f"mu = {'n/a' if s.mu is None else f'{s.mu:.4f}'}, V_cr = {s.V_cr:.4f}, "
              f"V(t_c) = {s.V_tc:.4f}, energy CCT = "
              + ("n/a" if s.cct_energy is None else f"{s.cct_energy:.4f} s"))
    t = Table("parameter", "d mu/dp", "d V_cr/dp", "d V(t_c)/dp", "d CCT_energy/dp (s)",
              title="exact sensitivities")
    f = lambda v: "n/a" if v is None else f"{v:+.6g}"  # noqa: E731
    for k in s.params:
        t.add_row(k, f(s.d_mu[k]), f(s.d_V_cr[k]), f(s.d_V_tc[k]), f(s.d_cct_energy[k]))
    con.print(t)
    con.print(f"energy function {s.energy_function}, criterion {s.criterion}: V_cr is the "
              f"{SOURCE_WORDS.get(s.source, s.source)}; energy CCT = the first exit"
              + (f" ({s.exit_reason})" if s.exit_reason else ""))
    for why in dict.fromkeys(s.not_differentiable.values()):
        keys = ", ".join(k for k, w in s.not_differentiable.items() if w == why)
        con.print(f"not differentiable ({_esc(keys)}): {_esc(why)}", soft_wrap=True)
    if s.message:
        con.print(f"note: {_esc(s.message)}", soft_wrap=True)


SOURCE_WORDS = {"pebs": "potential at the fault-on trajectory's exit point",
                "cuep": "energy of the controlling UEP", "uep": "energy of the closest UEP",
                "boundary": "minimum of V over the edge of Omega"}


def print_optimize(case, objective, r, rescreen: dict | None = None) -> None:
    if r.solver != "ipopt":
        return _print_worst(case, objective, r, rescreen)
    from rich.table import Table

    con = _console()
    color = "green" if r.success else "red"
    con.print(f"[bold]{case.name}[/bold]/{case.variant_name}: {objective}: IPOPT "
              f"[{color}]{r.status}[/{color}] in {r.iterations} iterations, objective "
              f"{r.objective:.6g}")
    t = Table("parameter", "optimum", title="optimal parameters")
    for k, v in r.params.items():
        t.add_row(k, f"{v:.6g}")
    con.print(t)
    if r.before:
        t = Table("", "mu", "V_cr", "CCT energy (s)", "CCT simulation (s)", "outcome at t_c",
                  title="verification (independent re-evaluation and simulation)")
        f = lambda v, d=4: "n/a" if v is None else f"{v:.{d}f}"  # noqa: E731
        for lab, d in (("before", r.before), ("after", r.after)):
            first = next(iter(d["faults"].values()), {})
            sim = first.get("simulated")
            t.add_row(lab, f(d.get("mu")), f(d.get("V_cr")), f(d.get("cct_energy")),
                      f(d.get("cct_simulation")), "n/a (no t_c)" if sim is None else str(sim))
        con.print(t)
    if r.message:
        con.print(f"[yellow]note:[/yellow] {_esc(r.message)}")


def _ms(v) -> str:
    return "n/a" if v is None else f"{1e3 * v:.1f}"


def _rescreen_cell(x: dict) -> str:
    """A re-screened row's measure: its simulated, confirmed or energy CCT, else margin."""
    for key, what in (("cct_simulation", "simulated CCT"), ("cct_confirmed", "confirmed CCT"),
                      ("cct_energy", "energy CCT")):
        if x.get(key) is not None:
            return f"{what} {_ms(x[key])} ms"
    return "margin n/a" if x.get("margin") is None else f"margin {x['margin']:.3g}"


def _print_worst(case, objective, r, rescreen) -> None:
    """The max-min on the energy verdict: parameters, per-fault CCTs before/after."""
    from rich.table import Table

    con = _console()
    color = "green" if r.success else "yellow"
    what = "worst energy CCT" if objective == "max-cct" else "worst mu"
    con.print(f"[bold]{case.name}[/bold]/{case.variant_name}: {objective} "
              f"({r.energy_function}, {r.criterion}): [{color}]{_esc(r.status)}[/{color}] "
              f"after {r.iterations} steps ({r.kkt.get('evaluations', 0)} verdicts), "
              f"{what} {r.before['objective']:.4g} -> {r.objective:.4g}")
    t = Table("parameter", "optimum", title="optimal parameters" + (
        f" (at a bound: {', '.join(r.kkt['active_bounds'])})" if r.kkt.get("active_bounds")
        else ""))
    for k, v in r.params.items():
        t.add_row(k, f"{v:.6g}")
    con.print(t)
    ver = r.verification
    if ver:
        cct = objective == "max-cct"
        t = Table("contingency", "energy CCT before (ms)" if cct else "mu before", "after",
                  "simulated CCT before (ms)", "after", "change (ms)",
                  title="verification: the simulated CCT of every contingency "
                        "(cct_simulation), before and after")
        val = _ms if cct else (lambda v: "n/a" if v is None else f"{v:.4f}")
        for row in ver["rows"]:
            sb, sa = row["simulated_before"], row["simulated_after"]
            ch = "n/a" if sb is None or sa is None else f"{1e3 * (sa - sb):+.1f}"
            t.add_row(row["fault"], val(row["value_before"]), val(row["value_after"]),
                      _ms(sb), _ms(sa), ch)
        con.print(t)
        lo_b, lo_a = ver["simulated_min_before"], ver["simulated_min_after"]
        con.print(f"smallest simulated CCT over the set: {_ms(lo_b)} -> {_ms(lo_a)} ms "
                  f"({1e3 * (lo_a - lo_b):+.1f} ms); confirmed CCT of the worst "
                  f"({ver['worst']}): {_ms(ver['confirmed_before'])} -> "
                  f"{_ms(ver['confirmed_after'])} ms")
    if rescreen:
        new = [x["contingency"] for x in rescreen["rows"] if not x["in_set"]]
        con.print(f"re-screen of the optimised grid ({rescreen['contingencies']}, by "
                  f"{rescreen['method']}): least secure "
                  + ", ".join(f"{x['contingency']} ({_rescreen_cell(x)})"
                              for x in rescreen["rows"])
                  + (f"; [yellow]new among the worst: {', '.join(new)}[/yellow]" if new
                     else "; the same contingencies"), soft_wrap=True)
    if r.message:
        con.print(f"[yellow]note:[/yellow] {_esc(r.message)}", soft_wrap=True)


def print_check(case, r) -> None:
    from rich.table import Table

    con = _console()
    t = Table("quantity", "points", "max abs error", "max rel error", "pass",
              title=f"{case.name}/{case.variant_name}: SymPy (expanded formulas) vs CasADi")
    for row in r.rows:
        t.add_row(row.quantity, str(row.points), f"{row.max_abs:.3e}", f"{row.max_rel:.3e}",
                  "[green]yes[/green]" if row.passed else "[bold red]NO[/bold red]")
    con.print(t)
    con.print(f"SymPy build {r.seconds['sympy build']:.2f} s, evaluation "
              f"{r.seconds['evaluate']:.2f} s; " + ("all within tolerance" if r.passed
                                                    else "[bold red]CHECK FAILED[/bold red]"),
              soft_wrap=True)


UNITS = {"P": "p.u. (system base)", "Q": "p.u.", "KP": "p.u. (PLL proportional gain)",
         "KI": "1/s (PLL integral gain)", "U": "p.u.", "J": "s (virtual inertia)",
         "D": "p.u. (damping)"}


def _machine_row(c, g) -> dict:
    """One machine as the data give it: H (s) and D on S_n, x'_d (p.u. on S_n), S_n (MVA,
    the base actually used) and whether it was raised above the data's MBASE."""
    Sb = c.base.S_base
    return {"name": g.name, "bus": g.terminal, "id": g.machine_id, "internal_bus": g.bus,
            "H": g.J * Sb / (2 * g.mbase), "D": g.D * Sb / g.mbase, "xd1": g.xd_p,
            "S_n": g.mbase, "S_n_data": g.mbase_data,
            "S_n_raised": bool(g.mbase > g.mbase_data + 1e-9)}


SG_UNITS = {"H": "s (inertia constant on S_n)", "D": "p.u. on S_n (damping)"}
# the --set keys without a number (case.parse_param_key, case._apply_machine_param)
KEY_FAMILIES = ("gfl.P|Q|KP|KI|i_max|i_max_rated|k_q|v_th: every GFL inverter (one value, "
                "or a list in the order above)",
                "gfm.P|U|J|D|i_max|i_max_rated: every GFM device in file order, machines "
                "included on the system base (i_max: the inverters only)",
                "sg.H|D: every synchronous machine (on its S_n)")


def _param_rows(c) -> list[dict]:
    """The numbered --set keys with their values: gflN.*, gfmN.* (GFM inverters, N their
    place among the case's GFM devices, as parse_param_key counts), sgN.* (machines, N
    their place among the machines: H and D on S_n) and slack.U."""
    rows = [{"key": f"gfl{k}.{a}", "device": d.name, "bus": d.bus, "value": getattr(d, a),
             "unit": UNITS[a]} for k, d in enumerate(c.gfl, 1) for a in ("P", "Q", "KP", "KI")]
    n_sg = 0
    for k, d in enumerate(c.gfm, 1):
        if d.kind == "machine":
            n_sg += 1
            g = _machine_row(c, d)
            rows += [{"key": f"sg{n_sg}.{a}", "device": d.name, "bus": g["bus"],
                      "value": g[a], "unit": SG_UNITS[a]} for a in ("H", "D")]
        else:
            rows += [{"key": f"gfm{k}.{a}", "device": d.name, "bus": d.bus,
                      "value": getattr(d, a), "unit": UNITS[a]} for a in ("P", "U", "J", "D")]
    rows.append({"key": "slack.U", "device": "slack", "bus": c.slack.bus,
                 "value": c.slack.U, "unit": "p.u."})
    return rows


def case_info(c) -> dict:
    """Everything a user needs to address a case from the command line (no formatting)."""
    params = _param_rows(c)
    faults = []
    for name, f in c.faults.items():
        # the TOML's own type names and a sentence, not Python class names or reprs
        d = {"name": name, "type": f.kind, "description": f.describe()}
        d.update({k: ([v.real, v.imag] if isinstance(v, complex) else v)
                  for k, v in f.__dict__.items() if k != "name"})
        faults.append(d)
    return {"case": c.name, "variant": c.variant_name, "file": c.file,
            "description": c.description, "network": c.network.source,
            "buses": int(c.network.n_bus), "branches": int(c.network.f_bus.size),
            "S_base": c.base.S_base, "f": c.base.f,
            "machines": [_machine_row(c, g) for g in c.gfm if g.kind == "machine"],
            "devices": ([{"kind": "GFL", "name": d.name, "bus": d.bus,
                          **_limit_row(c, d, gfl=True)} for d in c.gfl]
                        + [{"kind": "SG" if d.kind == "machine" else "GFM", "name": d.name,
                            "bus": d.bus, **_limit_row(c, d)} for d in c.gfm]
                        + [{"kind": "slack", "bus": c.slack.bus,
                            "name": "infinite bus" if c.slack.infinite else
                            "angle reference only (its generator a machine; no infinite bus)"}]),
            "parameters": params, "key_families": list(KEY_FAMILIES), "faults": faults,
            "variants": {k: {"description": v.description, "params": dict(v.params)}
                         for k, v in c.variants.items()},
            "contingency_lists": ["bus-faults (every bus)", "line-trips (fault-and-trip)"],
            "notes": list(c.notes)}


def _limit_row(c, g, gfl: bool = False) -> dict:
    """An inverter's current limit (C20, C21): i_max on S_base (None: unlimited), rating;
    a GFL's ride-through settings (None without a limit)."""
    if not gfl and g.kind == "machine":
        return {}
    on = math.isfinite(g.i_max)
    row = {"i_max": g.i_max if on else None, "S_n": g.mbase or None,
           "i_max_rated": g.i_max * c.base.S_base / g.mbase if on and g.mbase else None}
    if gfl:
        row.update({"k_q": g.k_q if on else None, "v_th": g.v_th if on else None,
                    "priority": g.priority if on else None,
                    "i_n": g.i_n(c.base.S_base) if on else None})
    return row


def print_cases(rows) -> None:
    from rich.table import Table

    con = _console()
    t = Table("case", "GFL", "GFM", "SG", "buses", "faults", "variants", "description",
              title="Bundled cases")
    for r in rows:
        t.add_row(r["name"], str(r["n_gfl"]), str(r["n_gfm"]), str(r["n_sg"]), str(r["buses"]),
                  ", ".join(r["faults"]), ", ".join(r["variants"]) or "-", r["description"])
    con.print(t)


def print_info(d) -> None:
    from rich.table import Table

    con = _console()
    con.print(f"[bold]{d['case']}[/bold] / {d['variant']}: {d['description']}", soft_wrap=True)
    con.print(f"  file {d['file']}; network {d['network']} ({d['buses']} buses, "
              f"{d['branches']} branches); S_base {d['S_base']} MVA, f {d['f']} Hz",
              soft_wrap=True)
    t = Table("key (--set)", "device", "bus", "value", "unit", title="Parameters")
    for p in d["parameters"]:
        t.add_row(p["key"], p["device"], str(p["bus"]), f"{p['value']:g}", p["unit"])
    con.print(t)
    con.print("  --set also takes, without a number: " + "; ".join(d["key_families"]),
              soft_wrap=True)
    if d["machines"]:
        t = Table("machine", "bus", "id", "H (s)", "D", "x'd (p.u.)", "S_n (MVA)",
                  title="Synchronous machines (classical; H, D, x'd on S_n)")
        for g in d["machines"]:
            t.add_row(g["name"], str(g["bus"]), g["id"], f"{g['H']:g}", f"{g['D']:g}", f"{g['xd1']:g}",
                      f"{g['S_n']:.4g}" + (" (raised)" if g["S_n_raised"] else ""))
        con.print(t)
    for n in d["notes"]:
        con.print(f"[yellow]note:[/yellow] {_esc(n)}", soft_wrap=True)
    t = Table("fault (--fault)", "type", "what happens", title="Faults")
    for f in d["faults"]:
        t.add_row(f["name"], f["type"], f["description"])
    con.print(t)
    if d["variants"]:
        t = Table("variant (--variant)", "description", "overrides", title="Variants")
        for k, v in d["variants"].items():
            t.add_row(k, v["description"], ", ".join(f"{a}={b}" for a, b in v["params"].items()))
        con.print(t)


def print_screen(case, r, tc) -> None:
    from rich.table import Table

    con = _console()
    if getattr(r, "method", "energy") == "simulation":
        _print_sim_screen(con, case, r, tc)
        return
    key = "(t_exit - t_c)/t_c" if tc is not None else "confirmed CCT (s)"
    t = Table("rank", "contingency", key, "mu", "verdict", "basis", "V_cr", "exit",
              "simulated", "note",
              title=f"{case.name}/{case.variant_name}: contingencies, least secure first")
    for row in r.ranking.rows:
        m = row["margin"]
        sim = row["simulated"] or (f"CCT {row['cct_simulation']:.4f} s"
                                   if row.get("cct_simulation") else "")
        ms = row.get("margin_note") or "n/a" if m is None else f"{m:.4f}"
        t.add_row(str(row["rank"]), row["contingency"], ms,
                  "n/a" if row.get("mu") is None else f"{row['mu']:.4f}", verdict_words(row["predicted"]),
                  _esc(row.get("basis") or ""),
                  "n/a" if row["V_cr"] is None else f"{row['V_cr']:.4f}",
                  str(row["exit_reason"] or ""), sim,
                  row.get("reason") or row["error"] or "")
    con.print(t)
    failed = getattr(r, "simulation_failed", 0)
    con.print(f"energy function {r.energy_function}; {r.computed} computed now, {r.confirmed} "
              f"simulated" + (f" ({failed} simulation{'s' if failed != 1 else ''} failed: "
                              f"see note)" if failed else "")
              + f"; store {r.out}/results.sqlite, ranking {r.out}/ranking.csv", soft_wrap=True)
    if r.by_basis:
        rule = (f"kappa = {r.kappa:g}: stable without a simulation only above it"
                if r.kappa is not None else "every energy-stable row proved (--prove)"
                if tc is not None else "each confirmed CCT proved by a certified run")
        con.print("rows by basis: " + ", ".join(f"{k} {v}" for k, v in sorted(
            r.by_basis.items())) + f" ({rule})", soft_wrap=True)
    for m in r.skipped:
        con.print(f"[yellow]note:[/yellow] {_esc(m)}", soft_wrap=True)


def _print_sim_screen(con, case, r, tc) -> None:
    from rich.table import Table

    key = "(360-d)/(360+d)" if tc is not None else "simulated CCT (s)"
    t = Table("rank", "contingency", key, "verdict", "outcome", "max angle (deg)", "note",
              title=f"{case.name}/{case.variant_name}: contingencies by simulation, least "
                    f"secure first")
    for row in r.ranking.rows:
        m = row["margin"]
        ms = (row.get("margin_note") or "n/a") if m is None else f"{m:.4f}"
        ang = row.get("max_angle_deg")
        t.add_row(str(row["rank"]), row["contingency"], ms, str(row["predicted"] or ""),
                  str(row.get("simulated") or ""), "" if ang is None else f"{ang:.1f}",
                  row.get("reason") or row["error"] or "")
    con.print(t)
    con.print(f"screen by simulation; {r.computed} computed now; store "
              f"{r.out}/results.sqlite, ranking {r.out}/ranking.csv", soft_wrap=True)
    for m in r.skipped:
        con.print(f"[yellow]note:[/yellow] {_esc(m)}", soft_wrap=True)
