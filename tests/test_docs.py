"""The docs hold together: every convention cited as "docs/method.md Cnn" (in the code, the
README, the docs, the benchmarks and the tests) is stated in docs/method.md, each convention
once; every section cited by name ("docs/method.md, Simulation") is a heading there; and
every relative link between the docs resolves, file and #anchor (GitHub's anchor rules)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
METHOD = ROOT / "docs" / "method.md"
DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
SOURCES = ([p for d in ("src", "benchmarks", "tests") for p in (ROOT / d).rglob("*.py")]
           + DOCS)

# "docs/method.md C11", "docs/method.md C20-C22", "docs/method.md C15, C24", also split over
# two string literals ("... (docs/method.md "\n f"C24 ...")
CITE = re.compile(r"method\.md(?:[\s\"'+]|\bf[\"'])*(C\d+(?:\s*[-–,]\s*C\d+)*)")
SECTION = re.compile(r"method\.md,\s+([A-Z][a-z]+)")
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def _cited(text: str) -> set[int]:
    out = set()
    for m in CITE.finditer(text):
        for part in re.split(r"\s*,\s*", m.group(1)):
            ends = [int(x) for x in re.findall(r"C(\d+)", part)]
            out.update(range(ends[0], ends[-1] + 1))
    return out


def _labels(text: str) -> list[int]:
    """Convention numbers stated in method.md: a bold label **Cnn. …** or a heading Cnn."""
    return [int(m.group(1)) for m in re.finditer(r"^(?:\*\*|#+ )C(\d+)\b", text, re.M)]


def _headings(text: str) -> list[str]:
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return [m.group(1).strip() for m in re.finditer(r"^#{1,6} (.+)$", text, re.M)]


def github_anchor(heading: str) -> str:
    """GitHub's anchor of a heading: its text without markup, lower case, every character
    but letters, digits, '_', '-' and spaces dropped, spaces to '-'."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    text = re.sub(r"[`*]", "", text).lower()
    text = "".join(c for c in text if c.isalnum() or c in "_- ")
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    out, seen = set(), {}
    for h in _headings(path.read_text()):
        a = github_anchor(h)
        n = seen.get(a, 0)
        seen[a] = n + 1
        out.add(a if n == 0 else f"{a}-{n}")       # duplicates get -1, -2, ...
    return out


def _links(path: Path) -> list[str]:
    text = re.sub(r"^```.*?^```", "", path.read_text(), flags=re.S | re.M)
    text = re.sub(r"`[^`\n]*`", "", text)
    return [t for t in LINK.findall(text) if not re.match(r"[a-z]+:", t)]


def test_github_anchor_rules():
    # as GitHub renders these headings (checked by hand against its rules)
    assert github_anchor("Reproducing the paper's 14-bus study") == \
        "reproducing-the-papers-14-bus-study"
    assert github_anchor("C18: measurements") == "c18-measurements"
    assert github_anchor("`energyfn screen` and the store") == "energyfn-screen-and-the-store"
    assert github_anchor("Paper study: measurements") == "paper-study-measurements"


def test_every_convention_is_stated_once_in_method_md():
    labels = _labels(METHOD.read_text())
    assert sorted(labels) == list(range(1, 28)), "C1-C27, each stated once"


def test_cited_conventions_and_sections_exist():
    stated = set(_labels(METHOD.read_text()))
    headings = _headings(METHOD.read_text())
    missing, cited = [], set()
    for path in SOURCES:
        text = path.read_text()
        for n in _cited(text):
            cited.add(n)
            if n not in stated:
                missing.append(f"{path.relative_to(ROOT)}: C{n}")
        for name in SECTION.findall(text):
            if not any(h.startswith(name) for h in headings):
                missing.append(f"{path.relative_to(ROOT)}: section {name!r}")
    assert not missing, missing
    assert len(cited) > 15           # the scan finds the code's citations at all


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_relative_links_resolve(path):
    bad = []
    links = _links(path)
    for target in links:
        file, _, anchor = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        if not dest.exists():
            bad.append(target)
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            bad.append(target)
    assert not bad, f"{path.name}: {bad}"


def test_measurements_are_linked_from_method_md():
    """Every section of measurements.md is reached from a convention in method.md."""
    linked = {t.partition("#")[2] for t in _links(METHOD) if t.startswith("measurements.md#")}
    sections = {a for a in _anchors(ROOT / "docs" / "measurements.md") if a.endswith("measurements")}
    assert sections and sections <= linked, sorted(sections - linked)
