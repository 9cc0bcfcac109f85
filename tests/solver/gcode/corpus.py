"""The third-party corpus under /work/shared/corpus (see its SOURCES.md) and how tests read it."""

from __future__ import annotations

import os
import re
from pathlib import Path

#: The shared corpus next to the repository (`../shared/corpus`), or $VECOMP_CORPUS.
CORPUS = Path(os.environ.get(
    "VECOMP_CORPUS", Path(__file__).resolve().parents[3].parent / "shared" / "corpus"))
AXES = ("X", "Y", "Z", "A", "B", "C")
_TCP_LINE_RE = re.compile(r"^([ \t]*)(M42[89]\b)", re.I | re.M)


def corpus_files() -> list[Path]:
    """Every G-code program of the corpus (.ngc, .nc, .gcode, CAMotics data/stdin)."""
    if not CORPUS.is_dir():
        return []
    return sorted(p for p in CORPUS.rglob("*") if p.is_file() and (
        p.suffix in (".ngc", ".nc", ".gcode") or p.name == "stdin"))


def read_text(path: Path) -> str:
    """File text with undecodable bytes kept (surrogateescape), so it encodes back exactly."""
    return path.read_bytes().decode("utf-8", "surrogateescape")


def encode(text: str) -> bytes:
    return text.encode("utf-8", "surrogateescape")


def without_tcp(text: str) -> str:
    """The boat programs with their M428 / M429 (remapped TCP on/off) lines commented out, as
    SOURCES.md prescribes for using rs274 as an oracle."""
    return _TCP_LINE_RE.sub(r"\1;\2", text)


def rel(path: Path) -> str:
    return str(path.relative_to(CORPUS))
