"""Whole real photographs through the pipeline: counting and the held-out split."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from tls_assist.evaluation.photos import main, photos, render, score
from tls_assist.training.dataset import default_data_root
from tls_assist.types import FrameResult


def write_pack(root: Path) -> None:
    for rel in ("gtsrb_crops/stop/00001_00000.png", "gtsrb_crops/yield/00002_00000.png",
                "tl_crops/red/a.jpg", "tl_crops/green/b.jpg"):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(root / rel), np.full((30, 30, 3), 128, np.uint8))
    (root / "gtsrb_crops/labels.csv").write_text(
        "file,cls,gtsrb_class_id,width,height,roi_x1,roi_y1,roi_x2,roi_y2\n"
        "stop/00001_00000.png,stop,14,30,30,1,1,29,29\nyield/00002_00000.png,yield,13,30,30,1,1,29,29\n")
    (root / "tl_crops/manifest.csv").write_text(
        "file,cls,package_split,width,height\nred/a.jpg,red,test,30,30\ngreen/b.jpg,green,train,30,30\n")


class ReadsStopAndRed:
    """A pipeline double that reports a stop sign and a red light in every photo; counts resets."""

    def __init__(self):
        self.resets = 0

    def reset(self):
        self.resets += 1

    def step(self, image):
        assert image.shape == (30, 30, 3)
        return FrameResult(frame=0, light="red", sign="stop")


def test_each_photo_is_scored_on_its_own_against_its_class(tmp_path):
    write_pack(tmp_path)
    chosen = photos(tmp_path)
    # one track per class: the split holds each out (at least one track per class goes to validation)
    assert [(p.pack, p.cls, p.held_out) for p in chosen] == [
        ("gtsrb_crops", "stop", True), ("gtsrb_crops", "yield", True),
        ("tl_crops", "red", True), ("tl_crops", "green", False)]
    double = ReadsStopAndRed()
    table = score(double, chosen)
    assert double.resets == 4
    assert table["gtsrb_crops"] == {"stop": {"right": 1, "of": 1, "held_out_right": 1, "held_out_of": 1},
                                    "yield": {"right": 0, "of": 1, "held_out_right": 0, "held_out_of": 1}}
    assert table["tl_crops"]["green"] == {"right": 0, "of": 1, "held_out_right": 0, "held_out_of": 0}
    assert "| gtsrb_crops | **all** | 1 / 2 | 1 / 2 |" in render(table)


def test_a_missing_pack_is_an_error_not_a_traceback(tmp_path, capsys):
    assert main(["--data-root", str(tmp_path)]) == 2
    assert "error:" in capsys.readouterr().err


@pytest.mark.skipif(not (Path(default_data_root()) / "tl_crops").is_dir(), reason="no data packs")
def test_the_shipped_pipeline_reads_real_photos(tmp_path, capsys):
    out = tmp_path / "photos.json"
    assert main(["--limit", "2", "--json", str(out)]) == 0
    table = json.loads(out.read_text())["table"]
    assert {c: v["of"] for c, v in table["gtsrb_crops"].items()} == {"speed_30": 2, "speed_60": 2, "yield": 2,
                                                                      "stop": 2}
    # the first photos of each folder are clear, well-lit objects: all read right by the shipped models
    assert all(v["right"] == v["of"] for pack in table.values() for v in pack.values())
    assert "| tl_crops | **all** |" in capsys.readouterr().out
