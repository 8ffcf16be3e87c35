"""MATPOWER networks: ``read_matpower`` reads and checks a ``.m`` case into
:class:`~energyfn.data.case.NetworkData`; ``read_network`` picks the reader by suffix
(PSS/E ``.raw`` by :mod:`energyfn.data.io.psse`)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ...errors import CaseError, read_data_file
from ..case import NetworkData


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
