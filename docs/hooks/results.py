"""MkDocs hook: the site serves the committed ``results/`` and ``reports/`` beside its pages.

The pages link those folders as ``../results/...`` and ``../reports/...``, the paths that are
right in a clone and on a forge. MkDocs only serves files under ``docs/``, so this hook adds the
two folders to the site's files (``site/results/``, ``site/reports/``: the HTML reports' own
``../results/`` links then work too) and points the pages' links at those copies.
"""

from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = ("results", "reports")
#: the kinds of file a page links or shows (not the ignored notebooks beside the reports)
SUFFIXES = {".png", ".csv", ".json", ".md", ".html"}
LINK = re.compile(r"(\]\(|src=\")\.\./(results|reports)/")


def on_files(files: Files, config) -> Files:
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*")):
            if path.is_file() and path.suffix in SUFFIXES:
                files.append(File(path.relative_to(ROOT).as_posix(), src_dir=str(ROOT),
                                  dest_dir=config["site_dir"],
                                  use_directory_urls=config["use_directory_urls"]))
    return files


def on_page_markdown(markdown: str, page, config, files) -> str:
    if page.file.src_uri.startswith(FOLDERS):  # a results/*.md page links its own neighbours
        return markdown
    return LINK.sub(r"\1\2/", markdown)
