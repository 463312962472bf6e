"""Heads the CARLA pack does not box, found by eye: the file against the pack, and what the builder makes of
them (a labelled head where its lamp reads, masked pixels where it does not, nothing without the option)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from tls_assist.evaluation.metrics import box_iou
from tls_assist.training import carla_lights
from tls_assist.training import dataset as ds
from tls_assist.types import LIGHT_STATES

DATA = Path(ds.default_data_root())
CARLA = DATA / "carla_od"
needs_data = pytest.mark.skipif(not (CARLA / "images").is_dir(), reason=f"shared data packs not present under {DATA}")


def test_the_file_says_how_each_round_was_made_and_lists_heads_only():
    doc = json.loads(carla_lights.GAPS_FILE.read_text())
    assert doc["what"] and all(r["how"] and r["checked"] for r in doc["rounds"])
    assert carla_lights.last_round() == 2
    for rounds, boxes, uncertain in [(1, 28, 1), (2, 41, 3), (None, 41, 3)]:
        heads = carla_lights.unboxed_heads(rounds)
        assert sum(map(len, heads.values())) == boxes
        assert sum(not certain for hs in heads.values() for _, certain in hs) == uncertain
        assert {stem.split("_")[0] for stem in heads} == {"Town01", "Town02", "Town03"}


def test_a_later_round_leaves_the_earlier_rounds_heads_as_they_were():
    first, both = carla_lights.unboxed_heads(1), carla_lights.unboxed_heads(2)
    assert carla_lights.unboxed_heads(0) == {}
    assert all(set(heads) <= set(both[stem]) for stem, heads in first.items())
    assert "Town02_007140" in both and "Town02_007140" not in first  # the 13 px green head of round 2


@pytest.mark.parametrize("entry, problem", [
    ({"box": [10, 10, 10, 20], "head": "certain", "round": 1}, r"box \[10, 10, 10, 20\] needs x1 < x2"),
    ({"box": [10, 30, 20, 20], "head": "certain", "round": 1}, r"box \[10, 30, 20, 20\] needs"),
    ({"box": [10, 10, 20, 30], "head": "maybe", "round": 1}, "head 'maybe' is not one of certain, uncertain"),
    ({"box": [10, 10, 20, 30], "head": "certain", "round": 2}, r"round 2 is not one of the file's rounds \[1\]"),
    ({"box": [10, 10, 20, 30], "head": "certain"}, "round None is not one of"),
])
def test_a_malformed_entry_is_named(tmp_path, entry, problem):
    path = tmp_path / "gaps.json"
    path.write_text(json.dumps({"rounds": [{"round": 1}], "boxes": {"Town01_000000": [entry]}}))
    with pytest.raises(ValueError, match=f"Town01_000000.*{problem}"):
        carla_lights.unboxed_heads(path=path)


def test_rounds_out_of_order_are_named(tmp_path):
    path = tmp_path / "gaps.json"
    path.write_text(json.dumps({"rounds": [{"round": 2}], "boxes": {}}))
    with pytest.raises(ValueError, match=r"rounds \[2\] must be numbered 1, 2"):
        carla_lights.last_round(path)


@needs_data
def test_every_added_head_is_unboxed_in_the_pack_and_inside_its_frame():
    for stem, heads in carla_lights.unboxed_heads().items():
        image = cv2.imread(str(CARLA / "images" / f"{stem}.jpg"))
        assert image is not None, stem
        H, W = image.shape[:2]
        pack = [b for _, c, b, _ in ds.carla_boxes(image, CARLA / "labels" / f"{stem}.txt")
                if c == ds.CARLA_TRAFFIC_LIGHT]
        for box, _ in heads:
            assert 0 <= box[0] < box[2] <= W and 0 <= box[1] < box[3] <= H, stem
            if pack:  # not a second box on a head the pack has
                assert box_iou(np.array([box], float), np.array(pack, float)).max() < 0.2, stem


@needs_data
@pytest.mark.parametrize("stem, state", [
    ("Town01_001980", "red"),  # a 20 px head whose lamp reads: a labelled positive
    ("Town02_001800", None),  # a 9 px head the lamp rule cannot read: masked, like the pack's unreadable heads
    ("Town02_001680", None),  # perhaps a head: masked whatever its lamp shows
])
def test_the_option_adds_each_head_after_the_label_lines(stem, state):
    image = cv2.imread(str(CARLA / "images" / f"{stem}.jpg"))
    labels = CARLA / "labels" / f"{stem}.txt"
    plain = ds.carla_boxes(image, labels)
    added = ds.carla_boxes(image, labels, unboxed_heads=carla_lights.last_round())
    [(box, _)] = carla_lights.unboxed_heads()[stem]
    assert added[:len(plain)] == plain
    assert added[len(plain):] == [(len(ds.read_yolo_labels(labels)), ds.CARLA_TRAFFIC_LIGHT, box, state)]

    frame = ds.load_carla_frame(CARLA / "images", CARLA / "labels", stem, unboxed_heads=carla_lights.last_round())
    before = ds.load_carla_frame(CARLA / "images", CARLA / "labels", stem)
    region = (slice(box[1], box[3]), slice(box[0], box[2]))
    assert np.array_equal(before.image[region], image[region])  # without the option: background
    if state in LIGHT_STATES:
        assert (state, tuple(float(v) for v in box)) in frame.boxes
        assert np.array_equal(frame.image[region], image[region])
    else:
        assert frame.boxes == before.boxes and not np.array_equal(frame.image[region], image[region])


@needs_data
def test_a_build_counts_the_heads_it_added_and_labels_them_in_the_training_tiles(tmp_path):
    stems = ds.list_carla(DATA)
    chosen = set(stems[:40] + [s for s in stems if s.startswith(ds.VAL_TOWNS)][:10])  # build_dataset's limit
    heads = {stem: h for stem, h in carla_lights.unboxed_heads().items() if stem in chosen}
    expected = sum(map(len, heads.values()))
    reads_red = 0
    for stem in heads:
        image = cv2.imread(str(CARLA / "images" / f"{stem}.jpg"))
        labels = CARLA / "labels" / f"{stem}.txt"
        reads_red += [st for *_, st in ds.carla_boxes(image, labels, 2)[len(ds.carla_boxes(image, labels)):]
                      ].count("red")
    assert expected > reads_red > 0  # Town01_001980's head reads red, Town01_001800's does not
    stats = {}
    for added in (0, 2):
        cfg = ds.DatasetConfig(seed=0, negative_tiles=0, variants_per_frame=1, rare_state_variants={},
                               signs_per_frame=(0,), unboxed_heads=added)
        stats[added] = ds.build_dataset(tmp_path / f"ds_{added}", cfg, limit_frames=40)
    assert stats[0]["unboxed_heads_added"] == 0 and stats[2]["unboxed_heads_added"] == expected
    assert stats[2]["config"]["unboxed_heads"] == 2
    red = {a: stats[a]["light_states_by_split"]["train"].get("light_red", 0) for a in stats}
    assert red[2] == red[0] + reads_red
