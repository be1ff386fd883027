"""Every citation of the design notes in the repository points at a section that exists.

Code, README, presets and tools cite ``docs/design.md §n`` (also ``§n-m`` and ``§n, §m``) and
``docs/figure12.md``. The older spelling ``DESIGN §n`` (the team's reference before the notes
were in the repository; same numbering) is checked the same way, so a branch that still
carries it cannot cite a section that does not exist.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"

#: Text files that can cite the notes.
_SUFFIXES = {".py", ".md", ".toml", ".txt", ".glsl", ".vert", ".frag", ".geom", ".cfg", ".ini", ".sh"}
#: Folders that are not the project's own text (virtual environments, caches, VCS data).
_SKIP_DIRS = {".git", ".hypothesis", ".pytest_cache", ".ruff_cache", "__pycache__", "build", "dist"}

_SECTIONS = r"§\s*\d+(?:\s*[-–]\s*\d+)?(?:\s*(?:,|/|and)\s*§\s*\d+(?:\s*[-–]\s*\d+)?)*"
#: ``docs/design.md §5``, ``design.md §3-4``, ``DESIGN §9, §10``.
DESIGN_REF = re.compile(r"(?:\bDESIGN\b|\bdesign\.md\b)\s*(" + _SECTIONS + ")")
#: ``docs/figure12.md §4`` (the page itself may be cited without a section).
FIGURE12_REF = re.compile(r"figure12\.md\b\s*(" + _SECTIONS + ")?")
#: ``figure12.md`` not preceded by ``docs/`` (bare, or ``shared/figure12.md``): not in the repository.
BARE_FIGURE12 = re.compile(r"(?<!docs/)(?<!\w)figure12\.md\b")


def section_numbers(text: str) -> set[int]:
    """Numbers of the ``## n. Title`` headings of a markdown page."""
    return {int(m.group(1)) for m in re.finditer(r"^## (\d+)\. \S", text, flags=re.M)}


def cited_sections(group: str) -> list[int]:
    """The section numbers of one citation: ``§4-5`` is 4 and 5, ``§9, §10`` is 9 and 10."""
    out: list[int] = []
    for m in re.finditer(r"(\d+)(?:\s*[-–]\s*(\d+))?", group):
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) else lo
        out.extend(range(lo, hi + 1))
    return out


def unresolved(text: str, design: set[int], figure12: set[int], *, in_docs: bool) -> list[str]:
    """What in ``text`` cites a section or file that does not exist (empty: all resolve)."""
    bad = []
    for m in DESIGN_REF.finditer(text):
        missing = [n for n in cited_sections(m.group(1)) if n not in design]
        if missing:
            bad.append(f"{m.group(0)!r}: no section {missing} in docs/design.md")
    for m in FIGURE12_REF.finditer(text):
        if m.group(1):
            missing = [n for n in cited_sections(m.group(1)) if n not in figure12]
            if missing:
                bad.append(f"{m.group(0)!r}: no section {missing} in docs/figure12.md")
    if not in_docs:  # inside docs/ the pages link to each other relatively
        bad.extend(
            f"{m.group(0)!r}: not a file of the repository; cite docs/figure12.md"
            for m in BARE_FIGURE12.finditer(text)
        )
    return bad


def _project_text_files():
    for path in sorted(REPO.rglob("*")):
        rel = path.relative_to(REPO)
        if any(part in _SKIP_DIRS or part.startswith(".venv") for part in rel.parts[:-1]):
            continue
        if path.is_file() and (path.suffix in _SUFFIXES or rel.as_posix() == ".ci/run"):
            yield path, rel


@pytest.fixture(scope="module")
def headings():
    return (
        section_numbers((DOCS / "design.md").read_text(encoding="utf-8")),
        section_numbers((DOCS / "figure12.md").read_text(encoding="utf-8")),
    )


def test_the_notes_have_their_numbered_sections(headings):
    design, figure12 = headings
    assert design == set(range(1, max(design) + 1)) and max(design) >= 10  # §1-§10 are cited
    assert figure12 == set(range(1, max(figure12) + 1))


def test_every_citation_in_the_repository_resolves(headings):
    design, figure12 = headings
    problems, n_citations = [], 0
    for path, rel in _project_text_files():
        if path == Path(__file__).resolve():
            continue  # this file's strings are the checker's own counter-examples
        text = path.read_text(encoding="utf-8", errors="replace")
        n_citations += len(DESIGN_REF.findall(text))
        for problem in unresolved(text, design, figure12, in_docs=rel.parts[0] == "docs"):
            problems.append(f"{rel}: {problem}")
    assert not problems, "\n".join(problems)
    assert n_citations > 50  # the walk did reach the code (about 90 citations)


def test_the_check_catches_a_missing_section_and_a_file_outside_the_repository(headings):
    design, figure12 = headings
    ok = "x (docs/design.md §4–5), y (DESIGN §9, §10), z (docs/figure12.md §2), docs/figure12.md"
    assert unresolved(ok, design, figure12, in_docs=False) == []
    beyond = max(design) + 1
    assert unresolved(f"see docs/design.md §{beyond}", design, figure12, in_docs=False)
    assert unresolved(f"see DESIGN §3-{beyond}", design, figure12, in_docs=False)
    assert unresolved(f"docs/figure12.md §{max(figure12) + 1}", design, figure12, in_docs=False)
    assert unresolved("the readings of figure12.md", design, figure12, in_docs=False)
    assert unresolved("the readings of shared/figure12.md", design, figure12, in_docs=False)
