"""Small builders for test values (importable because pytest puts this folder on sys.path via conftest.py)."""

from __future__ import annotations

from tls_assist.types import Detection


def det(cls: str, conf: float = 0.9, box: tuple[float, float, float, float] = (100, 100, 110, 125)) -> Detection:
    return Detection(cls, conf, box)


def at(cls: str, x: float, conf: float = 0.9, size: float = 20) -> Detection:
    """A detection whose box starts at column ``x`` (so boxes of one test do not overlap unless meant to)."""
    return Detection(cls, conf, (x, 100, x + size * 0.5, 100 + size))
