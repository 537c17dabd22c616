"""The README and the docs pages: their figures come from files (tools/docs_figures.py), every
declared figure is marked on a page, the sections that code cites exist, the README is a
short guide whose set-up commands come first, and no page tells the project's history."""

import re
from pathlib import Path

import pytest
from docs_figures import FIGURE, PAGES, README, ROOT, TABLE, differences, rendered, unmarked

#: A citation of a docs page's section in code or in a page: docs/PAGE.md, "Heading".
CITATION = re.compile(r'docs/([\w-]+)\.md,\s*(?:#:\s*)?\\?"([^"\\]+)\\?"')
#: Where citations may stand: the code, its configuration and the docs themselves.
CITING = [p for pattern in ("*.py", "*.toml", "Makefile", "*.md", "*.html", "*.js")
          for folder in ("legible", "training", "app", "study", "contracts", "benchmarks",
                         "tools", "tests", "templates", "static", "docs", ".")
          for p in (ROOT / folder).glob(pattern if folder == "." else f"**/{pattern}")
          if "vendor" not in p.parts and p.name != "test_docs.py"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_marked_figure_and_table_is_what_its_file_says(page):
    assert differences(page.read_text()) == [], "run `make figures` and commit"


def test_every_declared_figure_is_marked_on_a_page():
    text = "".join(p.read_text() for p in PAGES)
    assert len(TABLE.findall(text)) >= 10 and len(FIGURE.findall(text)) >= 40
    assert unmarked() == []


def test_a_figure_typed_by_hand_is_caught():
    """A figure edited in a page, not in its file, is named; rewriting restores it."""
    text = (ROOT / "docs" / "results.md").read_text()
    figure = FIGURE.search(text)
    drifted = text.replace(figure.group(0), f"9{figure.group(0)}", 1)
    assert differences(drifted) == [f"figure {figure.group(2)}: page "
                                    f"{'9' + figure.group(1)!r}, files {figure.group(1)!r}"]
    table = TABLE.search(text)
    cell = table.group(3).splitlines()[2]
    edited = text.replace(cell, cell.replace("|", "| 0", 1), 1)
    assert differences(edited) == [f"table {table.group(2)}: the page's differs from its files"]
    assert rendered(edited) == rendered(text) == text


def headings(page: Path) -> list[str]:
    return [line.lstrip("#").strip() for line in page.read_text().splitlines()
            if line.startswith("#")]


def test_every_cited_section_exists():
    """Code and pages cite a section as `docs/PAGE.md, "Heading"` (a heading's start); each
    one names a page and a heading it has. A citation of the README's sections would rot
    with the README's brevity, so there is none."""
    cited = [(path, m.group(1), re.sub(r"\s+(?:#:\s*)?", " ", m.group(2))) for path in CITING
             for m in CITATION.finditer(path.read_text(encoding="utf-8")) if m.group(1) != "PAGE"]
    assert len(cited) >= 20
    broken = []
    for path, page, heading in cited:
        target = ROOT / "docs" / f"{page}.md"
        if not target.exists() or not any(h.startswith(heading) for h in headings(target)):
            broken.append(f"{path.relative_to(ROOT)}: docs/{page}.md, {heading!r}")
    assert broken == []
    readme_cites = [str(p.relative_to(ROOT)) for p in CITING
                    if re.search(r'README,? \(?"', p.read_text(encoding="utf-8"))]
    assert readme_cites == []


def test_a_broken_citation_is_caught():
    text = 'see docs/clips.md, "No such section"'
    page, heading = CITATION.search(text).groups()
    assert page == "clips" and not any(h.startswith(heading)
                                       for h in headings(ROOT / "docs" / "clips.md"))


def test_the_readme_is_a_short_guide_that_starts_with_the_set_up():
    lines = README.read_text().splitlines()
    assert len(lines) <= 200
    first = "\n".join(lines[:40])
    assert "make demo" in first and "make test" in first
    linked = set(re.findall(r"\]\(docs/([\w-]+\.md)\)", README.read_text()))
    assert linked >= {"results.md", "study.md", "cli.md", "methods.md", "benchmarks.md",
                      "architecture.md", "install.md"}
    assert all((ROOT / "docs" / name).exists() for name in linked)


#: What history looks like in prose: issue numbers, sessions and stops, earlier versions.
HISTORY = re.compile(r"#\d+\b|\bissue\b|\bthis (?:stop|session)\b|\bearlier (?:recipe|bundle|version)"
                     r"|\bprevious (?:commit|bundle|version)|\bstarting design\b"
                     r"|\bcommit [0-9a-f]{7}\b", re.I)


@pytest.mark.parametrize("page", [*PAGES, ROOT / "CONTRIBUTING.md"], ids=lambda p: p.name)
def test_no_page_tells_the_history_of_the_work(page):
    found = [line for line in page.read_text().splitlines() if HISTORY.search(line)]
    assert found == []


def test_the_commit_message_hook_refuses_a_subject_over_72_characters(tmp_path):
    """`make install` points git at .githooks/; its commit-msg hook keeps subjects short."""
    import subprocess

    hook = ROOT / ".githooks" / "commit-msg"
    for subject, code in (("x" * 72, 0), ("x" * 73, 1), ("é" * 72, 0)):
        message = tmp_path / "MSG"
        message.write_text(f"# a comment git strips\n{subject}\n\nThe body may be as long as it "
                           f"likes: {'y' * 200}\n", encoding="utf-8")
        done = subprocess.run([str(hook), str(message)], capture_output=True, text=True,
                              env={"LC_ALL": "C.UTF-8", "PATH": "/usr/bin:/bin"})
        assert done.returncode == code, (subject, done.stderr)
        assert ("at most 72" in done.stderr) == bool(code)
