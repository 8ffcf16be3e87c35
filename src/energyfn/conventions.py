"""Names shared by the verdict and the command line (no heavy imports here)."""

CRITERIA = ("cuep", "pebs", "uep", "min")
# chosen by measurement (benchmarks/audit_soundness.py, docs/method.md C16)
DEFAULT_CRITERION = "pebs"
