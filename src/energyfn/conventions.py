"""Names shared by the verdict and the command line (no heavy imports here)."""

CRITERIA = ("cuep", "pebs", "uep", "min")
# chosen by measurement (benchmarks/audit_soundness.py, docs/method.md C16)
DEFAULT_CRITERION = "pebs"
# the energy functions (docs/method.md C18): the paper's V, eqs. (21)-(24), and the
# transient energy function with its path-dependent part by the ray approximation
ENERGY_KINDS = ("paper", "tef")
# the energy function every verdict uses unless told (chosen by measurement, C18)
ENERGY_FUNCTION = "tef"


def check_kind(kind: str | None) -> str:
    """``kind`` checked against ENERGY_KINDS (None: the default, ENERGY_FUNCTION)."""
    from .errors import ParameterError

    kind = ENERGY_FUNCTION if kind is None else kind
    if kind not in ENERGY_KINDS:
        raise ParameterError(f"unknown energy function {kind!r}; use one of "
                             f"{', '.join(ENERGY_KINDS)}")
    return kind
