"""The README and docs/ link only to files in this repository (a bare clone is the product)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("**/*.md"))]


def test_every_relative_link_resolves() -> None:
    checked = 0
    for doc in DOCS:
        for target in LINK.findall(doc.read_text()):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue  # absolute URLs and in-page anchors
            path = (doc.parent / target.split("#", 1)[0]).resolve()
            assert path.exists(), f"{doc.relative_to(ROOT)} links to missing {target}"
            assert ROOT in path.parents or path == ROOT, f"{doc.name}: {target} leaves the repo"
            checked += 1
    assert checked >= 3  # the README links to the docs


def test_nothing_points_outside_the_repo() -> None:
    for doc in DOCS:
        text = doc.read_text()
        assert "../shared" not in text, doc
