"""The repository's Markdown documents point only at files that exist: the docs cross-reference each other (the
model card, its experiment log, the per-stage READMEs) and the figures they cite, and text moves between them."""

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = sorted(p for p in REPO.rglob("*.md")
              if not any(part.startswith(".") or part == "runs" for part in p.relative_to(REPO).parts))
#: a Markdown link or image: [text](target) or ![alt](target), the target up to a space, ')' or '#'
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s#]+)(?:#[^)\s]*)?\)")


def relative_links(text: str) -> list[str]:
    """The link targets of ``text`` that are paths in the repository (not URLs or mail addresses)."""
    return [t for t in LINK.findall(text) if not re.match(r"[a-z][a-z0-9+.-]*:", t)]


@pytest.mark.parametrize("text, links", [
    ("see [the card](MODEL_CARD.md) and ![sheet](failures/a.jpg)", ["MODEL_CARD.md", "failures/a.jpg"]),
    ("[Speed](README.md#speed), [site](https://example.org/x.md), [mail](mailto:a@b.c)", ["README.md"]),
    ("`[not a link]` and [text] (spaced) ", []),
])
def test_relative_links_are_found(text, links):
    assert relative_links(text) == links


def test_the_docs_are_found():
    names = {p.relative_to(REPO).as_posix() for p in DOCS}
    assert {"README.md", "tls_assist/models/MODEL_CARD.md", "tls_assist/models/WHAT_WAS_TRIED.md"} <= names


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.relative_to(REPO).as_posix())
def test_relative_links_resolve(doc):
    broken = [t for t in relative_links(doc.read_text(encoding="utf-8")) if not (doc.parent / t).exists()]
    assert not broken, f"{doc.relative_to(REPO)} links to missing files: {broken}"
