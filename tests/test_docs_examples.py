"""The code blocks of docs/library.md run as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.accuracy
def test_library_examples_run(tmp_path, monkeypatch):
    text = (ROOT / "docs" / "library.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 3
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scenarios").mkdir()
    (tmp_path / "scenarios" / "paper.yaml").write_text((ROOT / "scenarios" / "paper.yaml").read_text())
    namespace: dict = {}
    for block in blocks:
        # Our own documentation, not user input.
        exec(compile(block, "docs/library.md", "exec"), namespace)
    assert namespace["tracks"]["smoother"].time_s.size > 0
    assert namespace["shift_hz"] > 0


def test_scenario_reference_is_current():
    """docs/scenario.md is generated from the schema; regenerate with `python -m sdftrack.scenario.docs`."""
    from sdftrack.scenario.docs import render

    assert (ROOT / "docs" / "scenario.md").read_text() == render()
