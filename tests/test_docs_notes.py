"""The design record stands alone in the repository.

- every ``NOTES P<k>`` the code or the docs cite has a ``P<k>`` heading in
  ``docs/paper_notes.md`` (the reading notes used to live outside the repository);
- no file points outside the repository into the shared working area;
- the README links the paper notes and the ArduPilot behaviour page, and
  ``docs/architecture.md`` says where the notes are;
- the links inside those two pages reach files and headings that exist.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration


ROOT = Path(__file__).resolve().parent.parent
NOTES = ROOT / "docs" / "paper_notes.md"
BEHAVIOUR = ROOT / "docs" / "ardupilot_behaviour.md"

# built from pieces so that this file does not match itself
FORBIDDEN = ("../" + "shared", "/work/" + "shared")
SKIP_DIRS = {".git", ".venv", "venv", "__pycache__", ".pytest_cache", ".ruff_cache",
             ".hypothesis", "runs", "out", "build"}

# "NOTES P4", "NOTES P8/P9", "NOTES P6-P10", "NOTES P5, P9", "NOTES P13 and P9", also
# broken over a line ("(NOTES\n    P13)")
_CITATION = re.compile(r"NOTES\s+(P\d+(?:\s*(?:/|,|-|\band\b)\s*P\d+)*)")
_NUMBER_OR_RANGE = re.compile(r"P(\d+)\s*-\s*P(\d+)|P(\d+)")
_HEADING = re.compile(r"^(#{1,6})\s+(.+?)\s*#*\s*$", re.MULTILINE)
_NOTE_HEADING = re.compile(r"^#{1,6}\s+P(\d+)\b", re.MULTILINE)
_LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def repo_files() -> list[Path]:
    """Files of the repository: git's tracked and untracked-but-not-ignored files, or (no
    git, e.g. an unpacked archive) a walk that skips virtualenvs, caches and run outputs."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=ROOT, capture_output=True, check=True, timeout=60,
        ).stdout
        files = [ROOT / p for p in out.decode("utf-8", "surrogateescape").split("\0") if p]
        if files:
            return [f for f in files if f.is_file()]
    except (OSError, subprocess.SubprocessError):
        pass
    found = []
    for dirpath, dirnames, filenames in os.walk(ROOT):
        dirnames[:] = [d for d in dirnames
                       if d not in SKIP_DIRS and not d.endswith(".egg-info")]
        found.extend(Path(dirpath) / f for f in filenames)
    return found


def cited_notes(text: str) -> set[int]:
    """Note numbers cited as ``NOTES P<k>`` in a text (ranges expanded).

    >>> sorted(cited_notes("NOTES P8/P9; (NOTES P6-P10) NOTES P13 and P2, NOTES\\n  P1"))
    [1, 2, 6, 7, 8, 9, 10, 13]
    >>> cited_notes("NOTES, after P10; NOTES P<k>")
    set()
    """
    numbers: set[int] = set()
    for citation in _CITATION.finditer(text):
        for lo, hi, single in _NUMBER_OR_RANGE.findall(citation.group(1)):
            if single:
                numbers.add(int(single))
            else:
                numbers.update(range(int(lo), int(hi) + 1))
    return numbers


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading.

    >>> github_anchor("P11 — the angle gamma of eq. (6) is measured from the wrong ray")
    'p11--the-angle-gamma-of-eq-6-is-measured-from-the-wrong-ray'
    >>> github_anchor("Gripper: an ACK is no evidence")
    'gripper-an-ack-is-no-evidence'
    """
    text = re.sub(r"`", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(markdown: str) -> set[str]:
    return {github_anchor(m.group(2)) for m in _HEADING.finditer(markdown)}


def citations_by_file() -> dict[int, list[str]]:
    where: dict[int, list[str]] = {}
    for path in repo_files():
        if path.suffix not in (".py", ".md", ".toml") or path == Path(__file__).resolve():
            continue
        text = path.read_text(encoding="utf-8", errors="replace")
        for k in cited_notes(text):
            where.setdefault(k, []).append(str(path.relative_to(ROOT)))
    return where


def test_every_cited_note_has_a_heading() -> None:
    where = citations_by_file()
    assert len(where) >= 10, f"hardly any NOTES citations found: {sorted(where)}"
    headed = {int(k) for k in _NOTE_HEADING.findall(NOTES.read_text(encoding="utf-8"))}
    missing = {f"P{k}": sorted(files)[:3] for k, files in where.items() if k not in headed}
    assert not missing, f"cited but without a heading in docs/paper_notes.md: {missing}"


def test_note_headings_are_unique_and_numbered_in_order() -> None:
    numbers = [int(k) for k in _NOTE_HEADING.findall(NOTES.read_text(encoding="utf-8"))]
    assert numbers == sorted(set(numbers)), numbers
    assert numbers[0] == 1


def test_nothing_points_outside_the_repository() -> None:
    offenders = []
    for path in repo_files():
        data = path.read_bytes()
        offenders += [f"{path.relative_to(ROOT)}: {s}" for s in FORBIDDEN if s.encode() in data]
    assert not offenders, offenders


@pytest.mark.parametrize("page", ["docs/paper_notes.md", "docs/ardupilot_behaviour.md"])
def test_readme_links_the_design_record(page: str) -> None:
    assert (ROOT / page).is_file()
    assert f"]({page})" in (ROOT / "README.md").read_text(encoding="utf-8")


def test_architecture_says_where_the_notes_are() -> None:
    head = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8").splitlines()[:5]
    assert any("NOTES P<k>" in line and "paper_notes.md" in line for line in head), head


@pytest.mark.parametrize("page", [NOTES, BEHAVIOUR], ids=lambda p: p.name)
def test_links_in_the_design_record_resolve(page: Path) -> None:
    broken = []
    for target in _LINK.findall(page.read_text(encoding="utf-8")):
        if re.match(r"[a-z]+://", target):
            continue
        file_part, _, anchor = target.partition("#")
        dest = (page.parent / file_part).resolve() if file_part else page
        missing_anchor = (dest.exists() and bool(anchor) and dest.suffix == ".md"
                          and anchor not in anchors(dest.read_text(encoding="utf-8")))
        if not dest.exists() or missing_anchor:
            broken.append(target)
    assert not broken, f"{page.name}: {broken}"
