"""The docs site's two pages that live at the repository's top, where people look for them
on a checkout: the home page is README.md and the contributing page is CONTRIBUTING.md.
Their links into docs/ point at the site's own pages instead, and their other links at
the repository's files, so one text serves both."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: Site page → the file at the repository's top whose text it shows.
TOP_LEVEL = {"index.md": "README.md", "contributing.md": "CONTRIBUTING.md"}
#: Pages of the repository that a top-level file names: on the site they are these.
SITE_PAGES = {"CONTRIBUTING.md": "contributing.md", "README.md": "index.md"}


def site_markdown(text: str) -> str:
    """A top-level file's markdown as a site page: `docs/x` becomes `x`."""
    text = re.sub(r"\]\(docs/", "](", text)
    for top, page in SITE_PAGES.items():
        text = text.replace(f"]({top})", f"]({page})")
    return text


def on_page_markdown(markdown: str, page, config, files) -> str:  # mkdocs' hook signature
    source = TOP_LEVEL.get(page.file.src_uri)
    if source is None:
        return markdown
    return site_markdown((ROOT / source).read_text(encoding="utf-8"))
