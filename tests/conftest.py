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


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The closed-loop tests run last. Once MetaDrive's panda3d engine has run an episode in a process, a later
    first import of triton (torch's compiler, which Ultralytics' training imports) segfaults in that process; in
    the other order both work. Only environments with both the ``[train]`` extra and ``tls-assist sim setup``
    have both, but there one ``pytest`` should still run the whole suite."""
    sim = REPO / "tests" / "sim"
    items.sort(key=lambda item: Path(item.path).is_relative_to(sim))
