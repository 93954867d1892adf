"""mkdocs hooks: pages link to the repository's result files (``../results/...``) so that
they read the same on GitHub; the site gets copies of those files, and every relative link
is checked to exist (a missing one fails the build, as ``--strict`` does for pages)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path
from typing import Any

from mkdocs.exceptions import PluginError

LINK = re.compile(r"\]\((?!https?:|mailto:|#)([^)\s#]+)")
DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
_outside: set[Path] = set()


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    source = DOCS / page.file.src_path
    for target in LINK.findall(markdown):
        path = (source.parent / target).resolve()
        if not path.exists():
            raise PluginError(f"{page.file.src_path}: link to {target}, which does not exist")
        if not path.is_relative_to(DOCS):
            _outside.add(path)
    return markdown


def on_post_build(config: Any) -> None:
    site = Path(config["site_dir"])
    for path in sorted(_outside):
        out = site / path.relative_to(ROOT)
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, out)
