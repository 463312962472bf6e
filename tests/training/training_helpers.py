"""Helpers shared by the dataset tests."""

from __future__ import annotations

from pathlib import Path


def read_labels(root: Path, split: str) -> dict[str, str]:
    """The label files of one split of a built dataset, by file name."""
    return {p.name: p.read_text() for p in sorted((root / "labels" / split).glob("*.txt"))}
