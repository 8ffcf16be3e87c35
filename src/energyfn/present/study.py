"""``energyfn study paper``: the paper's Section IV reproduced on the bundled case, with the
paper's numbers beside ours, written to DIR/report.md and PNG figures."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np

from ..verdict.assess import assess
from ..data.case import GFL
from ..network.machines import load_case
from ..outputs import write_text, writable_dir
from ..verdict.cct import critical_clearing_time
from ..analysis.critical import critical_energy
from ..analysis.energy import energy_function
from ..analysis.equilibria import find_sep
from ..errors import EnergyfnError
from ..model.model import build_model
from .report import md_table as _table
from ..simulation.options import SimOptions
from ..simulation.scenario import scenario
from ..simulation.simulate import Simulator
from ..workflows.validate import DEFAULT_VERDICT, validate

# --- the paper's published numbers (Tables II-IV); '*' marks table errata (docs/method.md) ---------------
TABLE_III = {
    "case1": {"V_cr": 7.877, "cct": 0.075, "cct_energy": 0.074,
              "rows": [(0.074, 7.709, "Stable"), (0.075, 7.945, "Critical"), (0.076, 8.182, "Unstable")]},
    "case2": {"V_cr": 9.535, "cct": 0.107, "cct_energy": 0.102,
              "rows": [(0.102, 9.300, "Stable"), (0.107, 10.299, "Critical"), (0.108, 10.500, "Unstable")]},
    "case3": {"V_cr": 7.596, "cct": 0.069, "cct_energy": 0.068,
              "rows": [(0.068, 7.344, "Stable"), (0.069, 7.592, "Critical"), (0.070, 7.841, "Unstable")]},
}
TABLE_IV = {
    "ug_sag": {
        (0.3, 0.35): [(0.050, 3.309, 0.580, "Stable"), (0.070, 7.585, 0.037, "Stable"),
                      (0.071, 7.844, 0.004, "Critical"), (0.072, 8.106, -0.029, "Unstable")],
        (1.0, 1.5): [(0.050, 3.208, 0.593, "Stable"), (0.070, 7.302, 0.073, "Stable"),
                     (0.072, 7.800, 0.010, "Critical"), (0.073, 8.053, -0.022, "Unstable")],
        (3.0, 3.5): [(0.050, 3.029, 0.615, "Stable"), (0.070, 6.789, 0.138, "Stable"),
                     (0.075, 7.945, -0.009, "Critical"), (0.076, 8.182, -0.039, "Unstable")],
        (10.0, 10.5): [(0.050, 2.496, 0.683, "Stable"), (0.070, 5.331, "0.138*", "Stable"),
                       (0.087, 8.353, -0.060, "Critical"), (0.088, 8.535, -0.084, "Unstable")],
    },
    "bus4_fault": {
        (0.3, 0.35): [(0.050, 3.522, 0.553, "Stable"), (0.070, 6.497, 0.175, "Stable"),
                      (0.082, 8.400, -0.066, "Critical"), (0.083, 8.558, -0.086, "Unstable")],
        (1.0, 1.5): [(0.050, 3.438, 0.564, "Stable"), (0.070, 6.292, 0.212, "Stable"),
                     (0.084, 8.404, -0.067, "Critical"), (0.085, 8.554, -0.086, "Unstable")],
        (3.0, 3.5): [(0.050, 3.298, 0.581, "Stable"), (0.070, 5.955, 0.244, "Stable"),
                     (0.088, 8.440, -0.071, "Critical"), (0.089, 8.576, -0.089, "Unstable")],
        (10.0, 10.5): [(0.050, 2.874, 0.635, "Stable"), (0.070, "5.955*", "0.244*", "Stable"),
                       (0.104, 8.401, -0.067, "Critical"), (0.105, 8.496, -0.079, "Unstable")],
    },
}
FAULT_LABEL = {"ug_sag": "U_g sag", "bus4_fault": "3-phase fault at bus 4 (paper's Bus 6)"}


def _paper(model, sep):
    """The paper's V: the study reproduces its tables whatever the default energy function."""
    return energy_function(model, sep, kind="paper")


def _f(v, fmt="{:.3f}"):
    if v is None:
        return "n/a"
    if isinstance(v, str):
        return v
    return fmt.format(v)




def all_gfl_case(case):
    """Replace every GFM of ``case`` by a GFL with GFL1's parameters, on the same bus (Sec. IV-C)."""
    g1 = case.gfl[0]
    new = tuple(case.gfl) + tuple(GFL(name=f"GFL{len(case.gfl) + k + 1}", bus=g.bus, P=g1.P,
                                      Q=g1.Q, KP=g1.KP, KI=g1.KI)
                                  for k, g in enumerate(case.gfm))
    return replace(case, gfl=new, gfm=(), variant_name=case.variant_name + "+all-GFL")


REPORT_HEAD = ["# energyfn: the paper's IEEE 14-bus study reproduced", "",
               "Bundled case `ieee14_mixed` (docs/method.md conventions). The paper's numbers are printed "
               "beside ours. docs/method.md: with the published case14 data the paper's numbers are close "
               "but not exact (SEPs within ~0.1 rad, V_cr within a few %, CCTs within ~20 %); the "
               "trends are what must hold. Outcomes are from the reduced-ODE IDAS simulation "
               "(30 s horizon); the criterion is `uep` (closest UEP inside Ω) unless stated.", ""]


def _tables_ii_iii(base, out: Path, say, results: dict) -> list[str]:
    """Tables II-III: SEP/UEP, V(t_c) at the paper's clearing times, CCTs."""
    md: list[str] = []
    say("Tables II-III: cases 1-3")
    md += ["## Tables II-III: cases 1-3 under the U_g sag", ""]
    rows2, rows3, rows_cct = [], [], []
    for v in ("case1", "case2", "case3"):
        model = build_model(base.variant(v))
        sep = find_sep(model)
        ce = critical_energy(model, sep, boundary=True, energy=_paper(model, sep))
        cct = critical_clearing_time(model, "ug_sag", "both", ce=ce, criterion="uep",
                                     energy="paper")
        rows2.append([v, ", ".join(f"{d:+.4f}" for d in sep.delta),
                      ", ".join(f"{d:+.4f}" for d in ce.uep.delta) if ce.uep else "n/a"])
        sim = Simulator(model)
        for tc, Vp, sp in TABLE_III[v]["rows"]:
            a = assess(model, "ug_sag", tc, simulate=True, critical=ce, simulator=sim,
                       criterion="uep", energy="paper")
            rows3.append([v, f"{tc:.3f}", f"{Vp:.3f}", _f(a.V_tc), f"{TABLE_III[v]['V_cr']:.3f}",
                          _f(a.V_cr), _f(a.mu), sp, a.simulated])
        rows_cct.append([v, f"{TABLE_III[v]['cct']:.3f}", _f(cct.cct_simulation, "{:.4f}"),
                         f"{TABLE_III[v]['cct_energy']:.3f}", _f(cct.cct_energy, "{:.4f}"),
                         _f(cct.ratio), _f(ce.V_boundary), ce.active])
        results[v] = {"V_cr": ce.value, "V_boundary": ce.V_boundary,
                      "cct_simulation": cct.cct_simulation, "cct_energy": cct.cct_energy}
    md += ["### SEP and selected UEP (Table II; ours, δ_L1, δ_L2, δ_M1, δ_M2)", "",
           _table(["case", "SEP (ours)", "UEP (ours)"], rows2), "",
           "Paper: case1 SEP (-0.0593, -0.0271, -0.1401, -0.1659), UEP (-0.3388, -0.5111, "
           "-0.8277, -2.6713); case2 SEP (-0.0153, 0.0703, 0.0116, -0.0533), UEP (-0.2673, "
           "-0.1372, -0.4191, -2.6754); case3 SEP (-0.0870, -0.1517, -0.1894, -0.2033), UEP "
           "(-0.4039, -0.9801, -1.0559, -2.7227).", "",
           "### V(t_c) at the paper's clearing times (Table III)", "",
           _table(["case", "t_c", "V_tc paper", "V_tc ours", "V_cr paper", "V_cr ours",
                   "μ ours", "paper", "simulated (ours)"], rows3), "",
           "### Critical clearing times", "",
           _table(["case", "CCT paper (sim)", "CCT ours (sim, 1 ms)", "CCT paper (energy est.)",
                   "CCT ours (energy)", "ratio energy/sim", "V_boundary (∂Ω)", "eq. (39) active"],
                  rows_cct), "",
           "The ∂Ω candidate (min of V over the boundary of the SEP's component of Ω) is "
           "about 0.9, far below the UEP candidate (docs/method.md C7); `criterion=min` would use it.", ""]
    return md


def _table_iv(base, out: Path, say, results: dict) -> list[str]:
    """Table IV: GFM damping D under both faults (case 1)."""
    md: list[str] = []
    md += ["## Table IV: GFM damping D under both faults (case 1)", "",
           "V and the equilibria do not depend on D; only Ω does. The paper prints one "
           "V_cr = 7.877 for every D. With the default rule (lowest type-1 UEP *inside Ω*) "
           "our V_cr follows Ω: where the GFM2-flip UEP leaves Ω (small D) no UEP qualifies "
           "and V_cr falls back to the ∂Ω candidate. The column μ (fixed V_cr) uses the "
           "D-independent UEP value of case 1, as the paper's header does.", ""]
    case1 = base.variant("case1")
    model1 = build_model(case1)
    s1 = find_sep(model1)
    V_fixed = critical_energy(model1, s1, boundary=True, energy=_paper(model1, s1)).V_uep
    for fname, table in TABLE_IV.items():
        rows, cctrows = [], []
        for D, prow in table.items():
            say(f"Table IV: {fname}, D = {D}")
            model = model1.with_params({"gfm.D": list(D)})
            sep = find_sep(model)
            ce = critical_energy(model, sep, boundary=True, energy=_paper(model, sep))
            sim = Simulator(model)
            for tc, Vp, mup, sp in prow:
                a = assess(model, fname, tc, simulate=True, critical=ce, simulator=sim,
                           criterion="uep", energy="paper")
                rows.append([f"{D}", f"{tc:.3f}", _f(Vp), _f(a.V_tc), _f(mup), _f(a.mu),
                             _f((V_fixed - a.V_tc) / V_fixed), _f(ce.value), sp, a.simulated])
            cct = critical_clearing_time(model, fname, "both", ce=ce, sim=sim, energy="paper",
                                         criterion="uep")
            cctrows.append([f"{D}", f"{prow[2][0]:.3f}", _f(cct.cct_simulation, "{:.4f}"),
                            _f(cct.cct_energy, "{:.4f}")])
            results.setdefault("table_iv", {}).setdefault(fname, {})[str(D)] = {
                "cct_simulation": cct.cct_simulation, "cct_energy": cct.cct_energy}
        md += [f"### {FAULT_LABEL[fname]}", "",
               _table(["(D1, D2)", "t_c", "V_tc paper", "V_tc ours", "μ paper", "μ ours",
                       "μ ours (fixed V_cr)", "V_cr ours", "paper", "simulated (ours)"], rows),
               "",
               _table(["(D1, D2)", "paper 'critical' t_c", "CCT ours (sim)", "CCT ours (energy)"],
                      cctrows), ""]
    md += ["`*`: table errata (docs/method.md) (μ = 0.138 contradicts V = 5.331; the short-circuit "
           "D = (10, 10.5), t_c = 0.070 row repeats the D = (3, 3.5) row).", ""]
    return md


def _figs_6_9(base, out: Path, say, results: dict) -> list[str]:
    """Figs. 6-9: trajectories, V(t) and r_max."""
    from . import plot

    md: list[str] = []
    say("Figs. 6-9: trajectories, V(t), r_max")
    model = build_model(base.variant("case1"))
    sep = find_sep(model)
    ce = critical_energy(model, sep, boundary=True, energy=_paper(model, sep))
    E = energy_function(model, sep, kind="paper")
    # 1 ms post-fault samples: the first swing is drawn smooth
    sim = Simulator(model, options=SimOptions(stop_on_settle=False, points_per_chunk=500))
    sc = scenario(model, model.case.faults["ug_sag"], sep)
    cct = results.get("case1", {}).get("cct_simulation") or 0.084
    tcs = [0.05, 0.07, round(cct, 3), round(cct + 0.002, 3)]
    trs = [sim.run(sc, tc, 10.0, energy=E) for tc in tcs]
    plot.plot_trajectories(trs, out / "fig7_9_phase_and_energy.png", V_cr=ce.value,
                           title="U_g sag, (D1, D2) = (3, 3.5): phase portraits and V(t)")
    plot.plot_rmax(trs[:3], out / "fig6_rmax.png",
                   [f"t_c = {tc:.3f} s ({tr.outcome.value})" for tc, tr in zip(tcs, trs)],
                   title="r_max vs ‖ω_L‖ along post-fault trajectories")
    frac = []
    for tr in trs:
        win = (tr.t >= tr.t_clear) & (tr.t <= tr.t_clear + 3.0)
        in_om = tr.lambda_min[win] > 0
        moving = tr.omega_L_norm[win] > 1e-6
        sel = in_om & moving
        inner = np.mean(tr.omega_L_norm[win][sel] <= tr.r_max[win][sel]) if sel.any() else 0
        frac.append(f"{tc_label(tr)} ({tr.outcome.value}): {100 * np.mean(in_om):.1f} % of "
                    f"the first 3 s after clearing inside Ω; of those samples "
                    f"{100 * inner:.1f} % have ‖ω_L‖ ≤ r_max, where V̇ < 0 is not guaranteed")
    md += ["## Figs. 6-9: trajectories, V(t) and r_max (case 1, U_g sag)", "",
           "![phase portraits and V(t)](fig7_9_phase_and_energy.png)", "",
           "![r_max](fig6_rmax.png)", "", *[f"* {s}" for s in frac], "",
           "Runs: " + ", ".join(f"t_c = {tc:.3f} s → {tr.outcome.value}"
                                for tc, tr in zip(tcs, trs)), ""]
    return md


def _figs_10_11(base, out: Path, say, results: dict) -> list[str]:
    """Figs. 10-11: mixed vs all-GFL."""
    from . import plot

    md: list[str] = []
    say("Figs. 10-11: mixed vs all-GFL")
    md += ["## Figs. 10-11: mixed vs all-GFL system, U_g sag, t_c = 0.10 s", ""]
    rows = []
    opts = SimOptions(stop_on_slip=False, stop_on_settle=False)
    model_c1 = build_model(base.variant("case1"))
    agl = build_model(all_gfl_case(base.variant("case1")))
    for D in ((3.0, 3.5), (20.0, 25.0)):
        mixed = model_c1.with_params({"gfm.D": list(D)})
        trs = []
        for mdl in (mixed, agl):
            sim = Simulator(mdl, options=opts)
            try:
                sc = scenario(mdl, mdl.case.faults["ug_sag"])
                trs.append(sim.run(sc, 0.10, 10.0, with_energy=False))
            except EnergyfnError as exc:
                trs.append(None)
                rows.append([str(D), mdl.case.variant_name, f"error: {exc}"])
        ok = [t for t in trs if t is not None]
        labs = [f"mixed (D = {D})", "all-GFL"][:len(ok)]
        tag = "fig10" if D == (3.0, 3.5) else "fig11"
        plot.plot_overlay(ok, out / f"{tag}_mixed_vs_allgfl.png", labs,
                          title=f"U_g sag, t_c = 0.10 s, GFM damping {D}: inverter by "
                                f"inverter, mixed vs all-GFL")
        for lab, tr in zip(labs, ok):
            slip = np.round((tr.x[-1, :tr.x.shape[1] // 2] - tr.x[0, :tr.x.shape[1] // 2])
                            / (2 * np.pi)).astype(int)
            rows.append([str(D), lab, tr.outcome.value, str(slip.tolist())])
        md += [f"![{tag}]({tag}_mixed_vs_allgfl.png)", ""]
    md += [_table(["GFM damping", "system", "outcome (10 s, no early stop)",
                   "net 2π slips per inverter"], rows), "",
           "Paper: with (3, 3.5) the mixed system loses synchronism while the all-GFL system "
           "settles at shifted SEPs; with (20, 25) the mixed system returns to its SEP.", ""]
    return md


def _figs_12_13(base, out: Path, say, results: dict) -> list[str]:
    """Figs. 12-13: the PLL ratio."""
    from . import plot

    md: list[str] = []
    say("Figs. 12-13: PLL ratio")
    md += ["## Figs. 12-13: PLL ratio λ = K_P/K_I, U_g sag, t_c = 0.075 s", ""]
    rows, trs, labs = [], [], []
    case1 = base.variant("case1")
    model_c1 = build_model(case1)
    for lam, KP in ((0.01, [0.2, 0.25]), (1.0, [20.0, 25.0])):
        model = model_c1.with_params({"gfl.KP": KP})
        sep = find_sep(model, require_stable=False)
        E = energy_function(model, sep, kind="paper")
        sim = Simulator(model)
        sc = scenario(model, model.case.faults["ug_sag"], sep)
        tr = sim.run(sc, 0.075, 10.0, energy=E)
        trs.append(tr)
        labs.append(f"λ = {lam}")
        rows.append([f"{lam}", _f(E.lambda_min(sep.delta)), _f(E.pll_ratio_bound(), "{:.4f}"),
                     "yes" if sep.stable else "no", _f(tr.V_clear), tr.outcome.value])
    plot.plot_time_series(trs, out / "fig12_pll_ratio.png", labs,
                          title="U_g sag, t_c = 0.075 s: PLL ratio")
    s1 = find_sep(model_c1)
    ce = critical_energy(model_c1, s1, boundary=True, energy=_paper(model_c1, s1))
    plot.plot_energy(trs, out / "fig13_pll_energy.png", labs, V_cr=ce.value,
                     V_cr_label="V_cr (λ = 0.01; λ = 1 has no certificate)",
                     title="V(t) for two PLL ratios")
    md += [_table(["λ", "λ_min(M(δ^s))", "bound (49) on λ", "small-signal stable",
                   "V(t_c)", "simulated"], rows), "",
           "![PLL ratio](fig12_pll_ratio.png)", "", "![V(t)](fig13_pll_energy.png)", "",
           f"With λ = 1 the SEP lies outside Ω (λ above the bound (49)), so no energy "
           f"certificate exists. Paper: λ = 1 loses synchronism at t_c = 0.075 s. Ours: "
           f"{trs[1].outcome.value} (λ = 0.01: {trs[0].outcome.value}).", ""]
    return md


def _validation(base, out: Path, say, results: dict) -> list[str]:
    """Verdicts against simulation over a t_c grid."""
    md: list[str] = []
    say("Validation: verdicts vs simulation")
    model = build_model(base.variant("case1"))
    tcs = np.round(np.arange(0.02, 0.1401, 0.005), 4)
    val = validate(model, ["ug_sag", "bus4_fault"], tcs, energy="paper")
    rows = []
    for f, byc in val.counts.items():
        for c, cnt in byc.items():
            vc = val.V_cr[f].get(c.split("+")[0])
            ce_f = val.cct[f].get(c)
            rows.append([f, c, f"{vc:.4f}" if vc else "n/a",
                         cnt["true_stable"], f"**{cnt['false_stable']}**", cnt["conservative"],
                         cnt["true_unstable"], cnt["uncertified"],
                         _f(ce_f / val.cct[f]["simulation"]) if ce_f and
                         val.cct[f]["simulation"] else "n/a"])
    md += ["## Validation: verdicts vs simulation (case 1)", "",
           f"t_c from {tcs[0]:.3f} to {tcs[-1]:.3f} s in 5 ms steps. Every criterion gives "
           f"its verdict by the first exit of the fault-on trajectory (docs/method.md C10); "
           f"`{DEFAULT_VERDICT}` is the default verdict (each point the energy does not "
           f"leave unproved confirmed by a "
           f"post-fault simulation into the certified ellipsoid, C11).", "",
           _table(["fault", "verdict", "V_cr", "true stable", "FALSE STABLE",
                   "conservative", "true unstable", "uncertified", "energy/sim CCT"], rows),
           ""]
    results["validation"] = val.counts
    return md


def _optimisation(base, out: Path, say, results: dict) -> list[str]:
    """The optimisation section (D and lambda sweeps, one optimisation)."""
    say("Optimisation: D and λ sweeps, one optimisation")
    return _optimisation_section(out)


def _optimisation_section(out) -> list[str]:
    """Study section: D and lambda sweeps (mu, V_cr, CCT) and one optimisation, before/after."""
    from ..design.optimize import evaluate, optimize
    from . import plot

    base = load_case("ieee14_mixed").variant("case1")
    model = build_model(base)
    md = ["## Sweeps and optimisation of GFM damping and PLL ratio (case 1)", ""]
    # D sweep: scale both D's
    scales = np.array([0.1, 0.25, 0.5, 1.0, 2.0, 3.0, 5.0])
    D0 = np.array([g.D for g in base.gfm])
    mus, vcrs, cct_e, cct_s = [], [], [], []
    for s in scales:
        mm = model.with_params({"gfm.D": (s * D0).tolist()})
        ev = evaluate(mm, ["ug_sag"], 0.07)
        mus.append(ev["mu"])
        vcrs.append(ev["V_cr"])
        cct_e.append(ev["cct_energy"])
        cct_s.append(ev["cct_simulation"])
    none2nan = lambda a: np.array([np.nan if v is None else v for v in a], float)  # noqa: E731
    plot.plot_sweep(scales * D0[0], {"μ (t_c = 0.07 s)": none2nan(mus), "V_cr": none2nan(vcrs),
                                     "CCT energy (s)": none2nan(cct_e),
                                     "CCT simulation (s)": none2nan(cct_s)},
                    out / "sweep_D.png", "D1 (D2 = 3.5/3 D1)", title="U_g sag: sweep of GFM damping")
    rows = [[f"{s * D0[0]:.2f}, {s * D0[1]:.2f}", _fmt3(a), _fmt3(b), _fmt3(c, 4), _fmt3(d, 4)]
            for s, a, b, c, d in zip(scales, mus, vcrs, cct_e, cct_s)]
    md += ["### D sweep (U_g sag, t_c = 0.07 s for μ)", "", _table(
        ["(D1, D2)", "μ", "V_cr", "CCT energy", "CCT simulation"], rows), "",
        "![D sweep](sweep_D.png)", "",
        "n/a: for small D the GFM2-flip UEP leaves Ω, so the default rule (lowest type-1 "
        "UEP inside Ω) has no UEP candidate; `energyfn vcr` then falls back to the ∂Ω "
        "candidate with a warning (docs/method.md C8).", ""]
    # lambda sweep: common ratio lambda = KP/KI
    lams = np.array([0.002, 0.01, 0.05, 0.1, 0.2, 0.5, 1.0])
    KI = np.array([g.KI for g in base.gfl])
    rows, lmins, cs = [], [], []
    for lam in lams:
        mm = model.with_params({"gfl.KP": (lam * KI).tolist()})
        sep = find_sep(mm, require_stable=False)
        E = energy_function(mm, sep, kind="paper")
        lm = E.lambda_min(sep.delta)
        r = critical_clearing_time(mm, "ug_sag", "simulation")
        lmins.append(lm)
        cs.append(r.cct_simulation)
        rows.append([f"{lam:g}", _fmt3(lm), _fmt3(E.pll_ratio_bound(), 4), _fmt3(r.cct_simulation, 4)])
    bound = energy_function(model, find_sep(model), kind="paper").pll_ratio_bound()
    plot.plot_sweep(lams, {"λ_min(M(δ^s))": np.array(lmins), "CCT simulation (s)": none2nan(cs)},
                    out / "sweep_lambda.png", "λ = K_P/K_I", title="U_g sag: sweep of PLL ratio",
                    logx=True, symlog=("λ_min(M(δ^s))",),
                    vlines={f"bound (49) = {bound:.4f}": bound})
    md += ["### PLL-ratio sweep (common λ = K_P/K_I)", "",
           _table(["λ", "λ_min(M(δ^s))", "bound (49)", "CCT simulation"], rows), "",
           "![lambda sweep](sweep_lambda.png)", "",
           "λ_min(M(δ^s)) changes sign at the bound (49): the SEP leaves Ω. In this case the "
           "simulated CCT barely moves with λ (the exact sensitivity dCCT/dK_P is of order "
           "1e-4 s per unit), so the PLL ratio acts on the certificate far more than on the "
           "dynamics.", ""]
    # one optimisation
    res = optimize(model, "max-cct", vary=["gfm.D"], bounds={"gfm.D": (0.5, 20.0)},
                   faults=["ug_sag"], t_clear=0.07, energy="paper")   # the paper's V
    b, a = res.before, res.after
    md += ["### Optimisation: maximise the energy CCT of the U_g sag over (D1, D2) ∈ [0.5, 20]²",
           "", f"IPOPT status `{res.status}` after {res.iterations} iterations; optimum "
           + ", ".join(f"{k} = {v:.3f}" for k, v in res.params.items()) + ".", "",
           _table(["", "μ (t_c = 0.07 s)", "V_cr", "CCT energy", "CCT simulation",
                      "outcome at 0.07 s"],
                     [["before", _fmt3(b["mu"]), _fmt3(b["V_cr"]), _fmt3(b["cct_energy"], 4),
                       _fmt3(b["cct_simulation"], 4), b["faults"]["ug_sag"]["simulated"]],
                      ["after", _fmt3(a["mu"]), _fmt3(a["V_cr"]), _fmt3(a["cct_energy"], 4),
                       _fmt3(a["cct_simulation"], 4), a["faults"]["ug_sag"]["simulated"]]]), ""]
    return md


def _fmt3(v, d=3):
    return "n/a" if v is None else f"{v:.{d}f}"


# in the report's order (the study always ran them in this order)
SECTIONS = (("III", _tables_ii_iii), ("IV", _table_iv), ("rmax", _figs_6_9),
            ("compare", _figs_10_11), ("pll", _figs_12_13), ("validate", _validation),
            ("optimize", _optimisation))


def paper_study(out: str | Path, progress: Callable[[str], None] | None = None,
                sections=("III", "IV", "compare", "pll", "rmax", "validate", "optimize")) -> Path:
    """Run the paper's study; returns the path of report.md. Each section is one builder
    of :data:`SECTIONS`, run in that order when listed in ``sections``."""
    out = writable_dir(out)                  # before 20 s of work, not after
    say = progress or (lambda s: None)
    t_start = time.perf_counter()
    md = list(REPORT_HEAD)
    base = load_case("ieee14_mixed")
    results: dict = {}
    for key, build in SECTIONS:
        if key in sections:
            md += build(base, out, say, results)
    md += [f"_Generated by energyfn in {time.perf_counter() - t_start:.1f} s._", ""]
    path = out / "report.md"
    write_text(path, "\n".join(md))
    write_text(out / "results.json", json.dumps(results, indent=2, default=str))
    return path


def tc_label(tr) -> str:
    return f"t_c = {tr.t_clear:.3f} s"
