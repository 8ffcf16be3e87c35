"""Readable terminal tables (rich) for the CLI."""

from __future__ import annotations

import numpy as np


def _console():
    from rich.console import Console

    return Console()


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
