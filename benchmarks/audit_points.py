"""Per-point verdicts of the soundness audit's own scenarios, dumped for a before/after diff
(a refactor must not change one verdict: issue 38's check).

    python benchmarks/audit_points.py --scenarios 14=100,9=80 --out after.json
    python benchmarks/audit_points.py --compare before.json after.json

Each scenario is ``audit_soundness.run_scenario`` (seed 20261213 by default, both energy
functions), timings dropped. ``--compare`` prints every difference in the simulated CCT,
the clearing times, the reference outcomes, the energy CCTs, the independent DAE check and
every criterion's verdicts, and their count; the checkout path in a skip message is ignored.
Run the same command in two checkouts (``PYTHONPATH=<checkout>/src``, with that checkout's
benchmarks) and compare the two files.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def dump(plan: dict[str, int], seed: int, out: str) -> None:
    import audit_soundness as a

    res = []
    for key, cnt in plan.items():
        for k in range(cnt):
            r = a.run_scenario((a.CASES[key], k, seed, ("paper", "tef"), (None, None,
                                                                          "saturation")))
            r.pop("time", None)
            for e in r.get("examples", []):
                e.pop("over", None)
            res.append(r)
            print(key, k, file=sys.stderr, flush=True)
    Path(out).write_text(json.dumps(res, default=str, indent=1, sort_keys=True))


def _skip(r) -> str | None:
    s = r.get("skipped")
    return None if s is None else re.sub(r"\S*/(models/)", r"\1", s)[:100]


def compare(before: str, after: str) -> int:
    a = {(r["case"], r["k"]): r for r in json.loads(Path(before).read_text())}
    b = {(r["case"], r["k"]): r for r in json.loads(Path(after).read_text())}
    if a.keys() != b.keys():
        print(f"different scenarios: {len(a)} against {len(b)}")
        return 1
    diff = points = 0
    for key in sorted(a):
        x, y = a[key], b[key]
        if _skip(x) or _skip(y):
            diff += _skip(x) != _skip(y)
            continue
        for f in ("cct", "tc", "ref", "cct_energy", "corrected", "independent", "verdicts"):
            if x.get(f) != y.get(f):
                print("difference", key, f, x.get(f), y.get(f))
                diff += 1
        points += sum(len(v) for v in x["verdicts"].values())
    print(f"{len(a)} scenarios, {points} verdicts (criterion x point), {diff} differences")
    return int(diff > 0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default="14=24,9=24,39=12,39m=4,39sg=4,39c=4,39cx=4,118=2")
    ap.add_argument("--seed", type=int, default=20261213)
    ap.add_argument("--out", default="audit_points.json")
    ap.add_argument("--compare", nargs=2, metavar=("BEFORE", "AFTER"))
    a = ap.parse_args(argv)
    if a.compare:
        return compare(*a.compare)
    plan = {k: int(v) for k, v in (kv.split("=") for kv in a.scenarios.split(","))}
    dump(plan, a.seed, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
