"""mkdocs hook: the notebooks (``notebooks/*.py``, jupytext percent files) as pages of the
site, from their one copy at the top of the repository.

mkdocs reads pages from ``docs/`` only; this hook adds each notebook to the site's files as
``notebooks/<name>.py`` (the path that ``nav`` names) before the mkdocs-jupyter plugin sees
them, and that plugin renders them without executing them (``execute: false``)."""

from pathlib import Path

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[2]


@event_priority(100)  # before mkdocs-jupyter's on_files, which turns them into pages
def on_files(files, config):
    for path in sorted((ROOT / "notebooks").glob("*.py")):
        files.append(
            File(
                f"notebooks/{path.name}",
                str(ROOT),
                config["site_dir"],
                config["use_directory_urls"],
            )
        )
    return files
