"""mkdocs hook: publish experiments/explore.ipynb, which lives outside docs/, as a page.

The notebook is added to the build's files under its own repository path
(``experiments/explore.ipynb``), before mkdocs-jupyter's ``on_files`` runs, so the
plugin renders it like any notebook in docs/ (not executed: ``execute: false``).
Nothing is copied or linked into docs/.
"""

from __future__ import annotations

import os

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File

NOTEBOOKS = ["experiments/explore.ipynb"]


@event_priority(100)  # before the plugins' on_files (mkdocs-jupyter wraps .ipynb files there)
def on_files(files, config):
    root = os.path.dirname(os.path.abspath(config["config_file_path"]))
    for path in NOTEBOOKS:
        files.append(File(path, src_dir=root, dest_dir=config["site_dir"],
                          use_directory_urls=config["use_directory_urls"]))
    return files
