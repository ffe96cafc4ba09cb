"""The repository's own papers: links that resolve, a LICENSE, a citation (issue 9)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md"))
PAGES = [ROOT / "README.md", *DOCS]

_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_EXTERNAL = ("http://", "https://", "mailto:")


def _without_code(text: str) -> str:
    """Markdown outside fenced and inline code (links there are not links)."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to '-'."""
    text = re.sub(r"[`*]", "", heading.strip().lower())  # GitHub keeps "_"
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


#: Targets the Sphinx build generates (docs/conf.py): absent from a clean clone.
_GENERATED = ("auto_examples/",)


def _anchors(path: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
    return {_slug(m) for m in re.findall(r"^#{1,6}\s+(.+?)\s*#*\s*$", text, flags=re.M)}


def _links(path: Path) -> list[str]:
    return _LINK.findall(_without_code(path.read_text()))


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves_inside_the_repo(page):
    for target in _links(page):
        if target.startswith(_EXTERNAL):
            continue
        file_part, _, anchor = target.partition("#")
        if file_part.startswith(_GENERATED):
            continue   # written by the site's build (sphinx-gallery), which fails on a bad link
        dest = (page.parent / file_part).resolve() if file_part else page
        assert dest.is_relative_to(ROOT), f"{page.name}: {target} points outside the repo"
        assert dest.exists(), f"{page.name}: {target} does not exist"
        if anchor and dest.suffix == ".md":
            assert anchor in _anchors(dest), f"{page.name}: no heading for #{anchor} in {dest.name}"


def test_the_link_checker_sees_links_and_catches_a_bad_one(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("[a](docs/x.md) ![i](img.png#z) `[no](code.md)` [w](https://e.org)\n"
                    "```\n[fenced](no.md)\n```\n[h](#a-b)\n")
    assert _links(page) == ["docs/x.md", "img.png#z", "https://e.org", "#a-b"]
    assert _slug("Rules that span keys") == "rules-that-span-keys"
    assert _slug("9. \"tau\" in (17)-(19) is pi") == "9-tau-in-17-19-is-pi"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_page_points_at_files_outside_the_repo(page):
    text = page.read_text()
    for outside in ("../shared", "shared/paper", "NOTES.md", "/work/", "/home/", "/tmp/"):
        assert outside not in text, f"{page.name} mentions {outside!r}, outside the repo"


def test_the_package_points_at_nothing_outside_the_repo():
    for path in (ROOT / "src" / "shiptrack").rglob("*"):
        if path.suffix in (".py", ".toml", ".md"):
            text = path.read_text(encoding="utf-8")
            for outside in ("../shared", "shared/paper", "NOTES.md", "/work/"):
                assert outside not in text, f"{path.relative_to(ROOT)} mentions {outside!r}"


def test_license_exists_and_matches_pyproject():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT"
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License\n")
    assert "Copyright (c) 2026 the shiptrack developers" in text
    assert "Permission is hereby granted, free of charge" in text
    assert 'THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND' in text


def _cff() -> dict:
    """A minimal reader for CITATION.cff's mapping keys and scalars (no yaml needed)."""
    text = (ROOT / "CITATION.cff").read_text()
    assert "\t" not in text
    top = dict(re.findall(r"^([a-z-]+):[ ]*(.*)$", text, flags=re.M))
    return {"text": text, "top": top}


def _readme_citation() -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index("\n## Citation")
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else None]


def test_citation_cff_parses_and_cites_the_paper_the_readme_gives():
    cff = _cff()
    top, text = cff["top"], cff["text"]
    assert top["cff-version"] == "1.2.0"
    assert top["title"] == "shiptrack" and top["type"] == "software"
    assert top["license"] == "MIT"
    assert top["version"] == tomllib.loads((ROOT / "pyproject.toml").read_text())[
        "project"]["version"]
    for key in ("message", "authors", "references"):
        assert key in top
    # the paper: the same title, authors and year in README and CITATION.cff
    readme = _readme_citation()
    quote = " ".join(line.lstrip("> ") for line in readme.splitlines() if line.startswith(">"))
    title = re.search(r'"([^"]+)"', quote).group(1)
    assert title == "Output feedback tracking control of surface ships"
    assert re.search(rf"^  - type: conference-paper\n    title: {re.escape(title)}$", text,
                     flags=re.M)
    for family in re.findall(r"[A-Z]\. (?:[A-Z]\. )?([A-Z][a-z]+)", quote.split('"')[0]):
        assert f"family-names: {family}" in text
    year = re.search(r"\b(19|20)\d\d\b", quote.split('"')[2]).group(0)
    assert f"year: {year}" in text
    # a DOI in one must be the DOI in the other; the README says when there is none
    readme_doi = re.findall(r"\b10\.\d{4,9}/\S+", readme)
    cff_doi = re.findall(r"^\s*doi:\s*(\S+)$", text, flags=re.M)
    assert [d.rstrip(".,)") for d in readme_doi] == cff_doi
    if not readme_doi:
        assert "No DOI is given" in readme and "no DOI is given" in text.replace("No DOI", "no DOI")


def test_the_cff_structure_is_well_formed_yaml_like():
    """Every line is a comment, a key, a list item or a continuation, indented by 2s."""
    lines = (ROOT / "CITATION.cff").read_text().splitlines()
    block = None  # indent of the key whose folded (>-) text follows
    for line in lines:
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        indent = len(line) - len(line.lstrip(" "))
        if block is not None and indent > block:
            continue  # folded scalar text
        assert indent % 2 == 0, line
        body = line.strip()
        assert re.match(r"^(- )?[a-z-]+:( .*)?$|^- [^:]+$", body), line
        block = indent + (2 if body.startswith("- ") else 0) if body.endswith(">-") else None
