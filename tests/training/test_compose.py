"""Composites: sign and real-light sources, track split, placement and pasting."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tls_assist.training import compose
from tls_assist.training.dataset import default_data_root

DATA = Path(default_data_root())
ICONS = DATA / "icons"
GTSRB = DATA / "gtsrb_crops"
needs_icons = pytest.mark.skipif(not ICONS.is_dir(), reason=f"icon pack not present at {ICONS}")
TL_CROPS = DATA / "tl_crops"
needs_tl_crops = pytest.mark.skipif(not (TL_CROPS / "manifest.csv").exists(),
                                    reason=f"tl_crops pack not present at {TL_CROPS}")
needs_gtsrb = pytest.mark.skipif(not (GTSRB / "labels.csv").exists(), reason=f"GTSRB pack not present at {GTSRB}")


def square_source(cls: str = "stop", size: int = 64, origin: str = "icon") -> compose.PasteSource:
    patch = np.zeros((size, size, 4), np.uint8)
    patch[..., 2] = 220
    patch[..., 3] = 255
    return compose.PasteSource(cls, patch, (0, 0, size, size), origin)


@pytest.mark.parametrize("name, track", [("00012_00029.png", "00012"), ("stop/00003_00010.png", "00003"),
                                         ("/a/b/12345_00000.png", "12345")])
def test_gtsrb_track(name, track):
    assert compose.gtsrb_track(name) == track


def test_split_tracks_is_disjoint_deterministic_and_per_class():
    rows = [{"cls": c, "track": f"{t:05d}"} for c in ("stop", "yield") for t in range(10)]
    a = compose.split_gtsrb_tracks(rows, 0.2, seed=3)
    b = compose.split_gtsrb_tracks(rows, 0.2, seed=3)
    assert a == b
    assert not (a["train"] & a["val"])
    assert len(a["train"]) + len(a["val"]) == 20
    for c in ("stop", "yield"):
        assert sum(1 for k in a["val"] if k[0] == c) == 2


@needs_gtsrb
def test_real_track_split_holds_out_about_a_fifth_of_each_class():
    rows = compose.read_gtsrb_labels(GTSRB)
    split = compose.split_gtsrb_tracks(rows, 0.2, seed=0)
    for c in compose.GTSRB_CLASSES:
        n_tr = sum(1 for k in split["train"] if k[0] == c)
        n_va = sum(1 for k in split["val"] if k[0] == c)
        assert n_va >= 1 and 0.15 <= n_va / (n_tr + n_va) <= 0.25, (c, n_tr, n_va)
    val_srcs = compose.load_gtsrb(GTSRB, split["val"])
    assert val_srcs and all((s.cls, s.track) in split["val"] for s in val_srcs)


@needs_icons
def test_icons_cover_every_sign_class():
    icons = compose.load_icons(ICONS)
    assert sorted(s.cls for s in icons) == sorted(compose.ICON_FILES)
    for s in icons:
        h, w = s.patch.shape[:2]
        x1, y1, x2, y2 = s.roi
        assert 0 <= x1 < x2 <= w and 0 <= y1 < y2 <= h and h == 256


@needs_gtsrb
def test_gtsrb_roi_is_the_sign_not_the_crop_border():
    srcs = compose.load_gtsrb(GTSRB)
    assert len(srcs) == 1600
    assert {s.cls for s in srcs} == set(compose.GTSRB_CLASSES)
    for s in srcs[::97]:
        h, w = s.patch.shape[:2]
        x1, y1, x2, y2 = s.roi
        assert 0 < x1 and 0 < y1 and x2 < w + 1 and y2 < h + 1  # inside the ~10 % border
        assert s.patch[(y1 + y2) // 2, (x1 + x2) // 2, 3] == 255  # opaque at the sign
        assert s.patch[0, 0, 3] < 128  # feathered at the crop corner


@pytest.mark.parametrize("seed", range(5))
def test_sample_height_in_range(seed):
    rng = np.random.default_rng(seed)
    hs = [compose.sample_height(rng) for _ in range(200)]
    assert compose.MIN_H <= min(hs) and max(hs) <= compose.MAX_H
    assert np.median(hs) < 35  # log-uniform: mostly small (distant) signs


def test_sample_place_mostly_right_and_near_horizon():
    rng = np.random.default_rng(0)
    pts = [compose.sample_place(rng, 640, 380, compose.sample_height(rng)) for _ in range(2000)]
    xs = np.array([p[0] for p in pts])
    ys = np.array([p[1] for p in pts])
    assert 0.65 < (xs > 320).mean() < 0.85
    assert (ys < 190 + 0.1 * 380).mean() > 0.95  # centres at or above the horizon band
    assert ys.min() > -40


@pytest.mark.parametrize("h", [8, 20, 45, 80])
def test_paste_box_matches_requested_height(h):
    frame = np.full((380, 640, 3), 128, np.uint8)
    rng = np.random.default_rng(h)
    p = compose.paste(frame, square_source(), (320, 150), h, rng, occlude_p=0.0, pole=False)
    assert p is not None and p.cls == "stop"
    x1, y1, x2, y2 = p.box
    # rotation (<= 7 deg) grows the axis-aligned box a little
    assert 0.95 * h <= y2 - y1 <= 1.25 * h + 1
    assert abs((y1 + y2) / 2 - 150) <= 1.5
    # the changed pixels lie inside the label box (+1 px of interpolation)
    ys, xs = np.nonzero(np.any(frame != 128, axis=2))
    assert xs.min() >= x1 - 1.5 and xs.max() <= x2 + 1.5 and ys.min() >= y1 - 1.5 and ys.max() <= y2 + 1.5


def test_paste_mostly_outside_frame_is_rejected():
    frame = np.full((380, 640, 3), 128, np.uint8)
    assert compose.paste(frame, square_source(), (-20, 150), 40, np.random.default_rng(0), pole=False) is None


def white_disc(size: int = 40) -> np.ndarray:
    patch = np.zeros((size, size, 4), np.uint8)
    yy, xx = np.mgrid[:size, :size]
    disc = (yy - size / 2) ** 2 + (xx - size / 2) ** 2 < (size / 2 - 1) ** 2
    patch[disc] = (235, 235, 235, 255)
    return patch


@pytest.mark.parametrize("scene, ratio, white", [
    (60, 1.5, 90),    # a dim CARLA street: the icon's white comes down to 1.5x the scene
    (60, 3.0, 180),
    (100, 2.0, 200),
    (150, 2.0, 235),  # a bright scene would need a brighter white: never brightened
])
def test_expose_to_scene_sets_the_white_to_the_scene_s_light(scene, ratio, white):
    frame = np.full((380, 640, 3), scene, np.uint8)
    patch = white_disc()
    out = compose.expose_to_scene(patch, frame, (320, 150), ratio)
    opaque = patch[..., 3] > 127
    assert np.percentile(compose.luminance(out)[opaque], 90) == pytest.approx(white, abs=1.5)
    np.testing.assert_array_equal(out[..., 3], patch[..., 3])  # the shape stays: only its light changes


def test_exposed_paste_keeps_the_box_and_marks_the_label():
    frame = np.full((380, 640, 3), 60, np.uint8)
    source = compose.PasteSource("speed_30", white_disc(64), (0, 0, 64, 64), "icon")
    kwargs = dict(occlude_p=0.0, pole=False)
    plain = compose.paste(frame.copy(), source, (320, 150), 30, np.random.default_rng(3), **kwargs)
    dim_frame = frame.copy()
    dim = compose.paste(dim_frame, source, (320, 150), 30, np.random.default_rng(3), exposure=1.5, **kwargs)
    assert dim.box == plain.box and dim.exposed and not plain.exposed
    x1, y1, x2, y2 = map(int, dim.box)
    assert compose.luminance(dim_frame[y1:y2, x1:x2]).max() < 110


def test_compose_frame_exposes_only_own_light_sources_and_keeps_its_draws():
    frame = np.full((380, 640, 3), 60, np.uint8)
    srcs = [square_source("stop", origin="icon"), square_source("yield", origin="tl_real")]
    plain, placed = compose.compose_frame(frame, srcs, np.random.default_rng(4), 6)
    dim, exposed = compose.compose_frame(frame, srcs, np.random.default_rng(4), 6, exposure_p=1.0,
                                         exposure_rng=np.random.default_rng(9))
    assert [(p.cls, p.box) for p in placed] == [(p.cls, p.box) for p in exposed]
    assert {p.origin for p in exposed if p.exposed} == {"icon"}
    assert all(p.exposed for p in exposed if p.origin == "icon") and not np.array_equal(plain, dim)


def test_compose_frame_is_deterministic_and_avoids_objects():
    frame = np.full((380, 640, 3), 100, np.uint8)
    srcs = [square_source(c) for c in ("stop", "yield", "speed_30")]
    avoid = [(500, 100, 520, 140)]
    a, pa = compose.compose_frame(frame, srcs, np.random.default_rng(7), 3, avoid)
    b, pb = compose.compose_frame(frame, srcs, np.random.default_rng(7), 3, avoid)
    np.testing.assert_array_equal(a, b)
    assert pa == pb and len(pa) >= 1
    assert np.all(frame == 100)  # input untouched
    for p in pa:
        x1, y1, x2, y2 = p.box
        assert 0 <= x1 < x2 <= 640 and 0 <= y1 < y2 <= 380
        assert not (x1 < 520 and 500 < x2 and y1 < 140 and 100 < y2)


@needs_tl_crops
@pytest.mark.parametrize("split, counts", [("train", {"red": 723, "green": 429, "yellow": 35}),
                                           ("test", {"red": 181, "green": 107, "yellow": 9})])
def test_real_lights_follow_the_package_split(split, counts):
    heads = compose.load_real_lights(TL_CROPS, split)
    assert {c: sum(h.cls == c for h in heads) for c in counts} == counts
    for head in heads[::50]:
        assert head.origin == "tl_real"
        assert head.roi == (0, 0, head.patch.shape[1], head.patch.shape[0])  # tightly cropped: the whole crop
        assert head.patch[..., 3].min() == 255


def test_real_lights_need_their_manifest(tmp_path):
    with pytest.raises(FileNotFoundError, match="tl_crops"):
        compose.load_real_lights(tmp_path, "train")


@pytest.mark.parametrize("head_h", [10.0, 25.0, 60.0, 90.0])
def test_light_heads_hang_above_the_horizon_inside_the_frame(head_h):
    rng = np.random.default_rng(3)
    for _ in range(200):
        x, y = compose.sample_light_place(rng, 640, 380, head_h)
        assert 0 <= x <= 640
        assert y - head_h / 2 >= 0  # the whole head is in the frame
        assert y <= 190 - head_h + 1e-6 or y == head_h / 2 + 1  # centre at least one head above the horizon


def test_compose_frame_pastes_lights_above_the_road():
    frame = np.full((380, 640, 3), 120, np.uint8)
    heads = [square_source("red", 40, "tl_real"), square_source("green", 40, "tl_real")]
    _, placed = compose.compose_frame(frame, heads, np.random.default_rng(0), 3, lights=True)
    assert placed and {p.cls for p in placed} <= {"red", "green"}
    for p in placed:
        assert p.origin == "tl_real"
        assert compose.LIGHT_MIN_H - 1 <= p.box[3] - p.box[1] <= compose.LIGHT_MAX_H * 1.2
        assert p.box[3] <= 190 + 2  # the head's bottom edge above the horizon
