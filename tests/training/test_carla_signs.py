"""CARLA's own signs typed by eye: the label file against the data pack, the paste sources cut from them, the
training frames that keep them and the held-out set of them."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from tls_assist.training import carla_signs, compose
from tls_assist.training import dataset as ds
from tls_assist.training import val_sets as vs
from tls_assist.types import ALL_CLASSES, LIGHT_STATES, SIGN_CLASSES

DATA = Path(ds.default_data_root())
CARLA = DATA / "carla_od"
needs_data = pytest.mark.skipif(not (CARLA / "images").is_dir(), reason=f"shared data packs not present under {DATA}")
TRAIN_TOWNS = ("Town01", "Town03", "Town04")


def test_the_label_file_types_signs_only():
    doc = json.loads(carla_signs.TYPES_FILE.read_text())
    assert doc["what"] and doc["checked"]
    types = carla_signs.sign_types()
    assert len(types) == len(doc["labels"]) == 22
    assert set(types.values()) <= set(SIGN_CLASSES)
    assert sum(stem.startswith(ds.VAL_TOWNS) for stem, _ in types) == 13  # held out: never trained on


@needs_data
def test_every_typed_sign_is_a_traffic_sign_box_of_the_pack():
    doc = json.loads(carla_signs.TYPES_FILE.read_text())
    for key, entry in doc["labels"].items():
        stem, _, index = key.rpartition(":")
        image = cv2.imread(str(CARLA / "images" / f"{stem}.jpg"))
        boxes = {i: b for i, c, b, _ in ds.carla_boxes(image, CARLA / "labels" / f"{stem}.txt")
                 if c == ds.CARLA_TRAFFIC_SIGN}
        assert list(boxes[int(index)]) == entry["box"], key


@needs_data
def test_paste_sources_come_from_the_training_towns_only():
    sources = carla_signs.carla_sign_sources(CARLA, TRAIN_TOWNS)
    assert len(sources) == 9 and {s.origin for s in sources} == {"carla"}
    assert not any(s.track.startswith(ds.VAL_TOWNS) for s in sources)
    for s in sources:
        h, w = s.patch.shape[:2]
        x1, y1, x2, y2 = s.roi
        assert s.patch.shape[2] == 4 and 0 < x1 < x2 < w and 0 < y1 < y2 < h  # a border of scene around the sign
        assert s.patch[(y1 + y2) // 2, (x1 + x2) // 2, 3] == 255 and s.patch[0, 0, 3] < 255  # feathered


@needs_data
def test_typed_signs_become_positives_the_rest_stay_masked():
    stem = "Town02_006720"  # one typed sign beside two untyped ones
    types = carla_signs.sign_types()
    typed = [i for (s, i) in types if s == stem]
    image = cv2.imread(str(CARLA / "images" / f"{stem}.jpg"))
    signs = [(i, b) for i, c, b, _ in ds.carla_boxes(image, CARLA / "labels" / f"{stem}.txt")
             if c == ds.CARLA_TRAFFIC_SIGN]
    assert typed and len(signs) > len(typed)
    masked = ds.load_carla_frame(CARLA / "images", CARLA / "labels", stem)
    kept = ds.load_carla_frame(CARLA / "images", CARLA / "labels", stem, sign_types=types)
    assert [c for c, _ in kept.boxes if c in SIGN_CLASSES] == [types[(stem, i)] for i in typed]
    assert not [c for c, _ in masked.boxes if c in SIGN_CLASSES]
    for i, (x1, y1, x2, y2) in signs:
        region = (slice(y1, y2), slice(x1, x2))
        same = np.array_equal(kept.image[region], image[region])
        assert same == (i in typed)  # a typed sign keeps its pixels, an untyped one is painted over


@needs_data
def test_carla_share_zero_keeps_the_draws_and_one_pastes_carla_signs_only():
    frame = cv2.imread(str(sorted((CARLA / "images").glob("Town03_*.jpg"))[0]))
    base = compose.load_icons(DATA / "icons")
    extra = carla_signs.carla_sign_sources(CARLA, TRAIN_TOWNS)
    a, pa = compose.compose_frame(frame, base, np.random.default_rng(1), 4)
    b, pb = compose.compose_frame(frame, base + extra, np.random.default_rng(1), 4)
    assert np.array_equal(a, b) and pa == pb
    _, pc = compose.compose_frame(frame, base + extra, np.random.default_rng(1), 6, carla_p=1.0)
    tallest = {c: max(s.roi[3] - s.roi[1] for s in extra if s.cls == c) for c in {s.cls for s in extra}}
    for p in pc:
        if p.cls in tallest:
            assert p.origin == "carla"
            assert p.box[3] - p.box[1] <= compose.CARLA_MAX_ZOOM * tallest[p.cls] + 2
        else:
            assert p.origin == "icon"  # stop and yield: no CARLA sign of theirs


@needs_data
def test_held_out_set_of_carla_signs(small_builds):
    a = small_builds[0]
    out = vs.build_val_variant(a, "carla_signs", ds.DatasetConfig(seed=5))
    assert out["images"] == 184
    assert sum(out["boxes"][s] for s in SIGN_CLASSES) == 13 and out["boxes"]["speed_30"] == 10
    n_sign = 0
    for label in sorted((a / "labels" / "val_carla_signs").glob("*.txt")):
        classes = [ALL_CLASSES[int(line.split()[0])] for line in label.read_text().splitlines()]
        origins = (a / "origins" / "val_carla_signs" / label.name).read_text().split()
        assert origins == [vs.CARLA_SIGN_ORIGIN if c in SIGN_CLASSES else "carla" for c in classes]
        n_sign += origins.count(vs.CARLA_SIGN_ORIGIN)
        assert all(c in LIGHT_STATES or c in SIGN_CLASSES for c in classes)
    assert n_sign == 13
