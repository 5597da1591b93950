"""The package's docstrings and comments cite documents and sections that exist in the repository."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted((ROOT / "src" / "keytween").rglob("*.py"))


def _headings(document: Path) -> list[str]:
    return [line.lstrip("#").strip() for line in document.read_text().splitlines() if line.startswith("#")]


def test_every_cited_document_exists_and_nothing_cites_a_missing_one():
    cited = set()
    for source in SOURCES:
        text = source.read_text()
        assert "DESIGN.md" not in text and "paper.md" not in text, source
        cited |= {(source, name) for name in re.findall(r"docs/([\w-]+\.md)", text)}
    assert cited
    for source, name in cited:
        assert (ROOT / "docs" / name).is_file(), f"{source.relative_to(ROOT)} cites docs/{name}"


def test_every_cited_section_is_a_heading_of_its_document():
    citations = [
        (source, name, section)
        for source in SOURCES
        for name, section in re.findall(r'docs/([\w-]+\.md), "([^"]+)"', source.read_text())
    ]
    assert len(citations) >= 5
    for source, name, section in citations:
        headings = _headings(ROOT / "docs" / name)
        assert any(heading.startswith(section) for heading in headings), (
            f'{source.relative_to(ROOT)} cites docs/{name}, "{section}", which has no such section'
        )
