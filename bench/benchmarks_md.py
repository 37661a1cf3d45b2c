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


def publish(lines: list[str], path: Path = BENCHMARKS) -> str:
    """Print a bench's section (``lines``, the first its ``## `` heading) and write it to
    BENCHMARKS.md in place of its earlier version; returns the text."""
    text = "\n".join(lines)
    print(text)
    write_section(lines[0], text, path)
    return text


def report(lines: list[str], write: bool = True, path: Path = BENCHMARKS) -> str:
    """A bench's ``--no-write`` switch: print the section only, or :func:`publish` it."""
    if not write:
        text = "\n".join(lines)
        print(text)
        return text
    return publish(lines, path)
