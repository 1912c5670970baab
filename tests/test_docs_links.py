"""The documentation is self-contained: every relative link in README.md and docs/*.md resolves.

A link's file must exist inside the repository, and a ``#fragment`` pointing into a Markdown file
must name one of its headings (GitHub's anchors: lower case, punctuation dropped, spaces to
hyphens). No document may point outside the repository.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: Generated from the code by the configs tooling, which has its own up-to-date test; links to
#: them are not checked here. Remove an entry once its file is committed.
GENERATED: set[Path] = set()  # docs/configs.md and docs/dqn-tuning.md are committed

_FENCE = re.compile(r"^\s*(```|~~~)")
_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_CODE_SPAN = re.compile(r"`[^`]*`")
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")


def _prose_lines(text: str, *, drop_code_spans: bool) -> list[str]:
    """The lines outside fenced code blocks (optionally without inline code spans)."""
    lines, fenced = [], False
    for line in text.splitlines():
        if _FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            lines.append(_CODE_SPAN.sub("", line) if drop_code_spans else line)
    return lines


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link in a heading keeps its text
    text = text.replace("`", "").strip().lower()
    text = "".join(c for c in text if c.isalnum() or c in " -_")
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    anchors: set[str] = set()
    seen: dict[str, int] = {}
    for line in _prose_lines(path.read_text(encoding="utf-8"), drop_code_spans=False):
        match = _HEADING.match(line)
        if match:
            slug = _slug(match.group(2))
            count = seen.get(slug, 0)
            seen[slug] = count + 1
            anchors.add(slug if count == 0 else f"{slug}-{count}")
    return anchors


def _links(path: Path) -> list[str]:
    return [
        target
        for line in _prose_lines(path.read_text(encoding="utf-8"), drop_code_spans=True)
        for target in _LINK.findall(line)
        if not re.match(r"^[a-z][a-z0-9+.-]*:", target)  # http:, https:, mailto: ...
    ]


def test_the_documents_exist():
    for name in ("README.md", "LICENSE", "docs/design.md", "docs/results.md", "docs/tuning.md"):
        assert (ROOT / name).is_file(), name


@pytest.mark.parametrize("doc", DOCS, ids=[str(d.relative_to(ROOT)) for d in DOCS])
def test_relative_links_resolve(doc):
    assert _links(doc), f"{doc.name} has no links; is the link pattern still right?"
    broken = []
    for target in _links(doc):
        file_part, _, fragment = target.partition("#")
        dest = (doc.parent / file_part).resolve() if file_part else doc
        if not dest.is_relative_to(ROOT):
            broken.append(f"{target} (outside the repository)")
            continue
        if dest in GENERATED:
            continue
        if not dest.exists():
            broken.append(f"{target} (no such file)")
        elif fragment and dest.suffix == ".md" and fragment not in _anchors(dest):
            broken.append(f"{target} (no heading with anchor #{fragment})")
    assert not broken, f"broken links in {doc.relative_to(ROOT)}: {broken}"


@pytest.mark.parametrize("doc", DOCS, ids=[str(d.relative_to(ROOT)) for d in DOCS])
def test_no_reference_outside_the_repository(doc):
    text = doc.read_text(encoding="utf-8")
    for outside in ("../shared", "/work/", "DESIGN.md"):
        assert outside not in text, f"{doc.relative_to(ROOT)} mentions {outside!r}"


def test_slug_follows_github():
    assert _slug("Speed (`make bench`, quiet machine)") == "speed-make-bench-quiet-machine"
    assert _slug("Which of the paper's claims held here") == "which-of-the-papers-claims-held-here"
    assert _slug("Compositionality: PC, OVC and PC+OVC") == "compositionality-pc-ovc-and-pcovc"
