"""Names shared by the verdict and the command line (no heavy imports here)."""

CRITERIA = ("cuep", "pebs", "uep", "min")
# chosen by measurement (benchmarks/audit_soundness.py, docs/method.md C16)
DEFAULT_CRITERION = "pebs"
# the energy function every verdict uses: the paper's V, eqs. (21)-(24) (docs/method.md)
ENERGY_FUNCTION = "paper"
