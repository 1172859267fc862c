"""The docs name ros2 CLI commands only beside what they need: an apt ROS install (PyPI has no ros2 CLI)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def blocks(text: str) -> list[str]:
    """Paragraphs and list items (a list item ends at the next item or a blank line)."""
    out: list[str] = []
    for para in re.split(r"\n\s*\n", text):
        out += re.split(r"\n(?=\s*[*-] )", para)
    return out


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_ros2_cli_mentions_say_they_need_an_apt_ros_install(path):
    missing = [b for b in blocks(path.read_text()) if re.search(r"`ros2 \w", b) and "apt ROS" not in b]
    assert not missing, missing
