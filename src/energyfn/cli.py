"""Command line: ``energyfn COMMAND CASE ...``. Heavy imports live inside the commands."""

from __future__ import annotations

import json
import sys
from typing import List, Optional

import typer

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Transient stability of mixed GFL/GFM inverter grids by a local "
                       "energy function. CASE is a TOML path or a bundled case name "
                       "(ieee14_mixed).")

VariantOpt = typer.Option(None, "--variant", "-v", help="Named variant of the case (e.g. case2).")
SetOpt = typer.Option(None, "--set", "-s",
                      help="Parameter override key=value, repeatable (gfm.D=10,10.5; gfl2.KI=30).")
JsonOpt = typer.Option(False, "--json", help="Print machine-readable JSON.")


@app.callback()
def _root() -> None:
    """energyfn command line."""


def _fail(exc: Exception) -> None:
    typer.echo(f"energyfn: error: {exc}", err=True)
    raise typer.Exit(code=2)


def parse_sets(sets: Optional[List[str]]) -> dict:
    from .errors import ParameterError

    out = {}
    for s in sets or []:
        if "=" not in s:
            raise ParameterError(f"--set expects key=value, got {s!r}")
        k, v = s.split("=", 1)
        parts = [x for x in v.replace(";", ",").split(",") if x.strip()]
        try:
            vals = [float(x) for x in parts]
        except ValueError:
            raise ParameterError(f"--set {k}: not a number in {v!r}") from None
        if not vals:
            raise ParameterError(f"--set {k}: no value")
        out[k.strip()] = vals[0] if len(vals) == 1 else vals
    return out


def load(case: str, variant: Optional[str], sets: Optional[List[str]]):
    """Load a case for the CLI: the named variant (or the file's default), then overrides."""
    from .case import load_case

    c = load_case(case)
    name = variant or c.default_variant
    if name:
        c = c.variant(name)
    if sets:
        c = c.with_params(parse_sets(sets), _source="--set")
    return c


def _emit_json(obj) -> None:
    typer.echo(json.dumps(obj, indent=2, allow_nan=False))


@app.command()
def sep(case: str = typer.Argument(..., help="Case TOML path or bundled name."),
        variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        json_out: bool = JsonOpt) -> None:
    """Pre-fault stable equilibrium point (SEP) and its small-signal spectrum."""
    from .errors import EnergyfnError

    try:
        from .equilibria import find_sep
        from .model import build_model

        c = load(case, variant, set_)
        model = build_model(c)
        eq = find_sep(model)
    except EnergyfnError as exc:
        _fail(exc)
        return
    if json_out:
        _emit_json({"case": c.name, "variant": c.variant_name, "states": eq.states,
                    "currents": eq.currents,
                    "eigenvalues": [[float(l.real), float(l.imag)] for l in eq.eigenvalues],
                    "stable": eq.stable})
        return
    from .report import print_sep

    print_sep(c, eq)


@app.command()
def ueps(case: str = typer.Argument(..., help="Case TOML path or bundled name."),
         variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
         exhaustive: bool = typer.Option(False, "--exhaustive",
                                         help="Add a Sobol multistart over [-pi, pi)^N."),
         json_out: bool = JsonOpt) -> None:
    """Equilibria around the SEP: type, energy V, lambda_min of the Omega matrix."""
    from .errors import EnergyfnError

    try:
        from .critical import closest_uep, find_equilibria
        from .model import build_model
        from .equilibria import find_sep

        c = load(case, variant, set_)
        model = build_model(c)
        s = find_sep(model)
        eqs = find_equilibria(model, s, exhaustive=exhaustive)
        sel = closest_uep(eqs, s)
    except EnergyfnError as exc:
        _fail(exc)
        return
    if json_out:
        _emit_json({"case": c.name, "variant": c.variant_name,
                    "selected": sel.as_dict() if sel else None,
                    "equilibria": [q.as_dict() for q in eqs]})
        return
    from .report import print_equilibria

    print_equilibria(c, eqs, sel)


@app.command()
def vcr(case: str = typer.Argument(..., help="Case TOML path or bundled name."),
        variant: Optional[str] = VariantOpt, set_: Optional[List[str]] = SetOpt,
        criterion: str = typer.Option("uep", "--criterion",
                                      help="uep (closest-UEP candidate, the paper's tables) "
                                           "or min (eq. 39 literally: the lower candidate)."),
        exhaustive: bool = typer.Option(False, "--exhaustive"),
        json_out: bool = JsonOpt) -> None:
    """Critical energy V_cr: the UEP candidate and the dOmega candidate, both reported."""
    from .errors import EnergyfnError

    try:
        from .critical import critical_energy
        from .equilibria import find_sep
        from .model import build_model

        c = load(case, variant, set_)
        model = build_model(c)
        s = find_sep(model)
        ce = critical_energy(model, s, criterion=criterion, exhaustive=exhaustive)
    except EnergyfnError as exc:
        _fail(exc)
        return
    if json_out:
        d = ce.to_dict(model.state_names)
        d = {"case": c.name, "variant": c.variant_name, **d}
        _emit_json(d)
        return
    from .report import print_vcr

    print_vcr(c, ce)


def main() -> None:  # pragma: no cover - entry point for python -m
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
