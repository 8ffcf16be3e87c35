"""Shared helpers for the tests: write ad-hoc case files on the bundled IEEE 14-bus network."""

from __future__ import annotations

from pathlib import Path

MODELS = Path(__file__).resolve().parents[1] / "models"


def write_case(tmp_path: Path, gfl_buses=(), gfm_buses=(), slack_bus=1, extra="",
               network=None, gfl_kw=None, gfm_kw=None) -> Path:
    """A TOML case with GFLs/GFMs on the given buses of case14 (or another network file)."""
    net = network or str(MODELS / "case14.m")
    gfl_kw = gfl_kw or {}
    gfm_kw = gfm_kw or {}
    lines = ["[case]", 'name = "adhoc"', f'network = "{net}"', "", "[slack]",
             f"bus = {slack_bus}", "U = 1.0", ""]
    for k, b in enumerate(gfl_buses):
        kw = dict(P=0.3 + 0.1 * k, Q=0.1, KP=0.2 + 0.05 * k, KI=20.0 + 5 * k)
        kw.update(gfl_kw)
        lines += ["[[gfl]]", f"bus = {b}"] + [f"{a} = {v}" for a, v in kw.items()] + [""]
    for k, b in enumerate(gfm_buses):
        kw = dict(P=0.4 + 0.1 * k, U=1.05, J=1.0 + 0.5 * k, D=3.0 + 0.5 * k)
        kw.update(gfm_kw)
        lines += ["[[gfm]]", f"bus = {b}"] + [f"{a} = {v}" for a, v in kw.items()] + [""]
    p = tmp_path / "adhoc.toml"
    p.write_text("\n".join(lines) + "\n" + extra)
    return p


SMIB_M = ("function mpc = smib\nmpc.version = '2';\nmpc.baseMVA = 100;\n"
          "mpc.bus = [\n1 3 0 0 0 0 1 1 0 0 1 1.1 0.9;\n2 1 0 0 0 0 1 1 0 0 1 1.1 0.9;\n];\n"
          "mpc.gen = [\n1 0 0 0 0 1 100 1 0 0 0 0 0 0 0 0 0 0 0 0 0;\n];\n"
          "mpc.branch = [\n1 2 0.01 0.2 0 0 0 0 0 0 1 -360 360;\n];\n")


def write_smib(tmp_path: Path, **gfm_kw) -> Path:
    """One GFM on bus 2 of a two-bus network (r + jx = 0.01 + j0.2), infinite bus at bus 1."""
    net = tmp_path / "smib.m"
    net.write_text(SMIB_M)
    return write_case(tmp_path, gfm_buses=(2,), network=str(net), gfm_kw=gfm_kw)
