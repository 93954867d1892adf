"""mkdocs hooks: pages link to the repository's result files (``../results/...``) so that
they read the same on GitHub. Here every relative link is checked to exist (a missing one
fails the build), links that leave ``docs/`` are pointed at a copy of their file inside the
site (``site/results/...``), and those files are copied there after the build."""

from __future__ import annotations

import posixpath
import re
import shutil
from pathlib import Path
from typing import Any

from mkdocs.exceptions import PluginError

LINK = re.compile(r"\]\((?!https?:|mailto:|#)([^)\s#]+)\)")
DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
_outside: set[Path] = set()


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    source = DOCS / page.file.src_path
    here = posixpath.dirname(page.file.dest_uri) or "."

    def relink(match: re.Match[str]) -> str:
        target = match.group(1)
        path = (source.parent / target).resolve()
        if not path.exists():
            raise PluginError(f"{page.file.src_path}: link to {target}, which does not exist")
        if path.is_relative_to(DOCS):
            return match.group(0)
        if not path.is_relative_to(ROOT):
            raise PluginError(f"{page.file.src_path}: link to {target}, outside the repository")
        _outside.add(path)
        return f"]({posixpath.relpath(path.relative_to(ROOT).as_posix(), here)})"

    return LINK.sub(relink, markdown)


def on_post_build(config: Any) -> None:
    site = Path(config["site_dir"])
    for path in sorted(_outside):
        out = site / path.relative_to(ROOT)
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, out)
