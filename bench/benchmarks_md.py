"""Write one section of BENCHMARKS.md, replacing an earlier version of it."""

from __future__ import annotations

from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "BENCHMARKS.md"


def write_section(title: str, text: str, path: Path = BENCHMARKS) -> None:
    """``text`` starts with ``title`` (a ``## `` heading); the old section of that title
    goes, the new one is appended."""
    old = path.read_text()
    start = old.find(title)
    if start >= 0:
        end = old.find("\n## ", start + 5)
        old = old[:start] + (old[end + 1:] if end >= 0 else "")
    path.write_text(old.rstrip() + "\n\n" + text)
