"""One small dataset build shared by the dataset and held-out-set tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from tls_assist.training import dataset as ds


@pytest.fixture(scope="session")
def small_builds(tmp_path_factory):
    """Two builds of the same 16 frames with the same seed (a, b) and their stats; skipped without the data."""
    data = Path(ds.default_data_root())
    if not (data / "carla_od" / "images").is_dir():
        pytest.skip(f"shared data packs not present under {data}")
    cfg = ds.DatasetConfig(seed=5, negative_tiles=4, variants_per_frame=1)
    a = tmp_path_factory.mktemp("a") / "ds"
    b = tmp_path_factory.mktemp("b") / "ds"
    sa = ds.build_dataset(a, cfg, limit_frames=16)
    sb = ds.build_dataset(b, cfg, limit_frames=16)
    return a, b, sa, sb
