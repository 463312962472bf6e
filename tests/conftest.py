"""Shared fixtures. Real data: the CARLA frames the repository ships under examples/carla/."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLE_FRAMES = REPO / "examples" / "carla"


@pytest.fixture(scope="session")
def example_frames() -> list[Path]:
    frames = sorted(EXAMPLE_FRAMES.glob("*.jpg"))
    assert frames, f"the repository's example frames are missing from {EXAMPLE_FRAMES}"
    return frames
