"""The docs say what holds now: no lab-notebook references in README.md or docs/*.md (history lives in
CHANGELOG.md), and docs/results.md is the generated section of `keytween eval --doc` under a fixed heading."""

import re
from pathlib import Path

import pytest

from keytween.evaluation.report import DOC_BEGIN, DOC_END

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

# A commit hash: 7-40 hex digits standing alone, with at least one digit and one letter (so that neither a
# number such as 1000000000 nor a word such as "defaced" counts).
HASH = re.compile(r"(?<![\w/.-])(?=[0-9a-f]*[0-9])(?=[0-9a-f]*[a-f])[0-9a-f]{7,40}(?![\w-])")
ISSUE = re.compile(r"(?<![\w&])#\d+\b|\b(?:issues?|PR|pull request)\s+#?\d+\b", re.IGNORECASE)
SESSION = re.compile(r"session", re.IGNORECASE)


def _findings(text: str) -> list[str]:
    found = []
    for number, line in enumerate(text.splitlines(), 1):
        for pattern, what in ((SESSION, "the word 'session'"), (ISSUE, "an issue reference"), (HASH, "a commit hash")):
            found += [f"line {number}: {what} {match.group()!r}" for match in pattern.finditer(line)]
    return found


def test_the_patterns_catch_what_they_are_for_and_nothing_else():
    assert _findings("measured in Session 12") and _findings("as issue 33 asks") and _findings("see #16")
    assert _findings("at commit `e69e842`") and _findings("git show 63140b6:src/x")
    assert not _findings("got 1000000000, limit 268,435,456; 0.0077 mm; `#tokens#start#end`; a decade; 0x1F")
    assert not _findings("docs/assets/eval-field/results.md; sha256 " + "ab12" * 16)


@pytest.mark.parametrize("page", PAGES, ids=lambda page: str(page.relative_to(ROOT)))
def test_a_page_has_no_session_issue_or_commit_references(page):
    found = _findings(page.read_text())
    assert not found, f"{page.relative_to(ROOT)} reads as a lab notebook (history goes to CHANGELOG.md): {found}"


def test_the_results_page_is_the_generated_section_under_a_fixed_heading():
    page = (ROOT / "docs" / "results.md").read_text()
    assert page.count(DOC_BEGIN) == 1 and page.count(DOC_END) == 1
    head, rest = page.split(DOC_BEGIN)
    _, tail = rest.split(DOC_END)
    assert not tail.strip(), "docs/results.md has hand-written text after the generated section"
    assert "keytween eval" in head and "--doc docs/results.md" in head  # it names the command that writes it
    assert "|" not in head and len(head.splitlines()) <= 12, "docs/results.md has hand-written tables or prose"


def test_the_sections_the_docs_cite_are_headings_of_their_pages():
    def headings(name: str) -> list[str]:
        page = ROOT / "docs" / name
        assert page.is_file(), f"docs/{name} is cited but does not exist"
        return [line.lstrip("#").strip() for line in page.read_text().splitlines() if line.startswith("#")]

    citations = [
        (page, name, section)
        for page in PAGES
        for name, section in re.findall(r'(?:docs/)?([\w-]+\.md)\)?, "([^"]+)"', re.sub(r"\s+", " ", page.read_text()))
    ]
    assert len(citations) >= 10
    for page, name, section in citations:
        assert any(heading.startswith(section) for heading in headings(name)), (
            f'{page.relative_to(ROOT)} cites {name}, "{section}", which has no such section'
        )
