"""The documents' relative links resolve: every ``[text](path#anchor)`` in README.md and docs/ names a
file of the repository and, for a Markdown file, one of its headings (GitHub's anchor rule: lower
case, punctuation dropped, spaces to hyphens, repeats numbered)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCUMENTS = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def slug(heading: str) -> str:
    text = re.sub(r"[`*]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    for match in re.finditer(r"^#{1,6}\s+(.+)$", FENCE.sub("", path.read_text()), re.M):
        s = slug(match.group(1))
        seen[s] = seen.get(s, -1) + 1
    # The first of a repeated heading keeps the plain slug, the later ones get -1, -2, ...
    return {s if i == 0 else f"{s}-{i}" for s, n in seen.items() for i in range(n + 1)}


def links(path: Path) -> list[str]:
    text = FENCE.sub("", path.read_text())
    return [m for m in re.findall(r"\]\(([^)\s]+)\)", text) if not re.match(r"^[a-z]+:", m)]


def test_slug_by_hand():
    assert slug("The prior's temperature, tuned in training worlds") == (
        "the-priors-temperature-tuned-in-training-worlds"
    )
    assert slug("Results: the `comparison` study") == "results-the-comparison-study"


@pytest.mark.parametrize("document", DOCUMENTS, ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_resolve(document):
    broken = []
    for link in links(document):
        path, _, anchor = link.partition("#")
        target = (document.parent / path).resolve() if path else document
        if not target.exists():
            broken.append(f"{link} (no such file)")
        elif anchor and target.suffix == ".md" and anchor not in anchors(target):
            broken.append(f"{link} (no such heading)")
        elif REPO not in target.parents and target != REPO:
            broken.append(f"{link} (outside the repository)")
    assert not broken, f"{document.relative_to(REPO)}: " + ", ".join(broken)
