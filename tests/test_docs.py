"""The README's library example runs as written and uses public names only."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_python_example_runs_with_public_names(capsys, tmp_path, monkeypatch):
    """The README's Python blocks, run in order in one namespace (the second uses the first's
    controller) in an empty folder: the run prints its status, the sweep writes its summary."""
    text = (ROOT / "README.md").read_text()
    assert "ehaarm._" not in text and "from ehaarm import _" not in text
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 2
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    out = capsys.readouterr().out
    assert out.startswith("ok") or out.startswith("PPC envelope violated")
    exec(compile(blocks[1], "README.md", "exec"), namespace)
    summary = (tmp_path / "out" / "my_sweep" / "summary.txt").read_text()
    assert "PID:" in summary and "PID_SOFT:" in summary


def test_readme_is_short_and_links_resolve():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    for link in re.findall(r"\]\((docs/[^)]+)\)", text):
        assert (ROOT / link).is_file(), link
