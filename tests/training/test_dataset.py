"""Dataset builder: tiling rules (table), YAML names, split hygiene and determinism on real data."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from training_helpers import read_labels
from tls_assist.evaluation.dataset import load_yolo_yaml
from tls_assist.training import dataset as ds
from tls_assist.types import ALL_CLASSES

DATA = Path(ds.default_data_root())
needs_data = pytest.mark.skipif(not (DATA / "carla_od" / "images").is_dir(),
                                reason=f"shared data packs not present under {DATA}")


@pytest.mark.parametrize(
    "name, box, window, expect_kept",
    [
        ("inside_native", (100, 100, 110, 120), (50, 50, 320), [(50, 50, 60, 70)]),
        ("inside_upscaled_2x", (100, 100, 110, 120), (50, 50, 160), [(100, 100, 120, 140)]),
        ("outside_dropped", (500, 100, 510, 120), (0, 0, 320), []),
        ("mostly_cut_masked", (315, 100, 335, 120), (0, 0, 320), []),
        ("slightly_cut_kept", (305, 100, 325, 120), (0, 0, 320), [(305, 100, 320, 120)]),
        ("too_small_masked", (100, 100, 102, 102), (0, 0, 320), []),
    ],
)
def test_cut_tile_table(name, box, window, expect_kept):
    img = np.full((380, 640, 3), 90, np.uint8)
    tile, kept = ds.cut_tile(img, [("red", box)], window, 320, min_visible=0.5, min_box_px=3)
    assert tile.shape == (320, 320, 3), name
    got = [tuple(round(v, 3) for v in b) for _, b in kept]
    assert got == [tuple(float(v) for v in e) for e in expect_kept], name


def test_cut_tile_masks_the_cut_box():
    img = np.full((380, 640, 3), 90, np.uint8)
    img[100:120, 315:335] = (0, 0, 255)
    tile, kept = ds.cut_tile(img, [("red", (315, 100, 335, 120))], (0, 0, 320), 320, 0.5, 3)
    assert kept == []
    assert tile[100:120, 315:320, 2].max() < 200  # the bright red stub was filled in


@pytest.mark.parametrize(
    "boxes, w, h, expected",
    [
        ([], 320, 320, ""),
        ([("red", (0, 0, 32, 64))], 320, 320, "0 0.050000 0.100000 0.100000 0.200000\n"),
        ([("speed_90", (160, 160, 320, 320))], 320, 320, "8 0.750000 0.750000 0.500000 0.500000\n"),
    ],
)
def test_yolo_lines(boxes, w, h, expected):
    assert ds.yolo_lines(boxes, w, h) == expected


def test_readme_settings_table_is_current():
    readme = Path(ds.__file__).with_name("README.md").read_text()
    assert ds.settings_table() in readme, ("run: python -m tls_assist.training dataset --settings, and paste it into "
                                           "tls_assist/training/README.md")


def test_every_setting_has_a_meaning_and_the_table_a_row():
    table = ds.settings_table()
    for f in dataclasses.fields(ds.DatasetConfig):
        assert f.metadata.get("meaning"), f.name
        assert f"| `{f.name}` |" in table


def test_the_settings_flag_prints_the_table(capsys):
    assert ds.main(["--settings"]) == 0
    assert capsys.readouterr().out == ds.settings_table()


def test_data_yaml_quotes_names(tmp_path):
    ds.write_data_yaml(tmp_path / "data.yaml", "val")
    text = (tmp_path / "data.yaml").read_text()
    assert '"off"' in text
    d = yaml.safe_load(text)
    assert d["names"] == {i: c for i, c in enumerate(ALL_CLASSES)}
    assert all(isinstance(v, str) for v in d["names"].values())  # `off` unquoted would be False
    assert d["train"] == "images/train" and d["val"] == "images/val"
    assert "path" not in d  # the root is the yaml's folder, wherever the dataset is moved


ULTRALYTICS_ROOT = """
import sys
from pathlib import Path
from tls_assist.training.train import setup_offline
setup_offline(Path(sys.argv[1]))
from ultralytics.data.utils import check_det_dataset
data = check_det_dataset(sys.argv[2])
print(data["train"]); print(data["val"])
"""


def _tiny_dataset(root: Path) -> Path:
    for split in ("train", "val"):
        (root / "images" / split).mkdir(parents=True)
        (root / "labels" / split).mkdir(parents=True)
        (root / "images" / split / "f.jpg").write_bytes(b"not read here")
        (root / "labels" / split / "f.txt").write_text("0 0.5 0.5 0.1 0.2\n")
    ds.write_data_yaml(root / "data.yaml", "val")
    return root


def test_a_moved_dataset_still_resolves_to_where_it_is(tmp_path):
    moved = tmp_path / "moved"
    _tiny_dataset(tmp_path / "built").rename(moved)
    assert [s.image_path.parent for s in load_yolo_yaml(moved / "data.yaml").samples] == [moved / "images" / "val"]
    pytest.importorskip("ultralytics", reason="the [train] extra (torch, Ultralytics) is not installed")
    env = {k: v for k, v in os.environ.items() if not k.startswith("YOLO_")}
    done = subprocess.run([sys.executable, "-c", ULTRALYTICS_ROOT, str(tmp_path / "cfg"), str(moved / "data.yaml")],
                          capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.splitlines()[-2:] == [str(moved / "images" / "train"), str(moved / "images" / "val")]


@needs_data
def test_build_is_deterministic(small_builds):
    a, b, sa, sb = small_builds
    for split in ("train", "val", "val_tiles"):
        la, lb = read_labels(a, split), read_labels(b, split)
        assert la and la == lb, split
    assert sa["boxes"] == sb["boxes"]


@needs_data
def test_val_frames_record_the_origin_of_every_label(small_builds):
    a, _, _, _ = small_builds
    labels = sorted((a / "labels" / "val").glob("*.txt"))
    assert labels
    for label in labels:
        origins = (a / "origins" / "val" / label.name).read_text().split()
        lines = label.read_text().splitlines()
        assert len(origins) == len(lines)
        for line, origin in zip(lines, origins):
            is_sign = ALL_CLASSES[int(line.split()[0])] in ("stop", "yield", "speed_30", "speed_60", "speed_90")
            assert origin in ({"icon", "gtsrb"} if is_sign else {"carla"})


@needs_data
def test_build_layout_and_split_hygiene(small_builds):
    a, _, stats, _ = small_builds
    for y in ("data.yaml", "data_full.yaml"):
        d = yaml.safe_load((a / y).read_text())
        assert list(d["names"].values()) == list(ALL_CLASSES)
    train = list((a / "images" / "train").glob("*.jpg"))
    val = list((a / "images" / "val").glob("*.jpg"))
    assert train and val
    assert not [p for p in train if p.name.startswith("Town02")]  # never train on Town02
    assert all(p.name.startswith("Town02") for p in val)
    assert stats["negative_images"].get("train", 0) >= 1  # negatives are kept
    assert json.loads((a / "stats.json").read_text())["images"] == stats["images"]
    for split in ("train", "val", "val_tiles"):
        for text in read_labels(a, split).values():
            for line in text.splitlines():
                c, *xywh = line.split()
                assert 0 <= int(c) < len(ALL_CLASSES)
                x, y, w, h = map(float, xywh)
                assert 0 <= x - w / 2 + 1e-6 and x + w / 2 <= 1 + 1e-6 and 0 <= y - h / 2 + 1e-6 and y + h / 2 <= 1 + 1e-6
                assert w > 0 and h > 0
    assert stats["boxes"]["train"]["off"] == 0


@needs_data
def test_held_out_tracks_never_reach_training(small_builds):
    _, _, stats, _ = small_builds
    from tls_assist.training import compose

    rows = compose.read_gtsrb_labels(DATA / "gtsrb_crops")
    split = compose.split_gtsrb_tracks(rows, stats["config"]["gtsrb_val_fraction"], stats["config"]["split_seed"])
    assert not (split["train"] & split["val"])
    assert sorted(f"{c}/{t}" for c, t in split["val"]) == stats["gtsrb_val_tracks"]


@needs_data
def test_every_seed_holds_out_the_same_tracks():
    """A model trained on a seed-1 build must not meet its own GTSRB tracks in a seed-0 build's held-out sets."""
    held_out = {seed: ds.gtsrb_tracks(ds.DatasetConfig(seed=seed))["val"] for seed in (0, 1, 7)}
    assert held_out[0] == held_out[1] == held_out[7]
    assert ds.gtsrb_tracks(ds.DatasetConfig(split_seed=1))["val"] != held_out[0]  # the split's own seed moves it


@needs_data
def test_load_carla_frame_masks_ignored_boxes():
    cdir = DATA / "carla_od"
    from collections import Counter

    st: Counter = Counter()
    fr = ds.load_carla_frame(cdir / "images", cdir / "labels", "Town03_000060" if (cdir / "images" / "Town03_000060.jpg").exists()
                             else sorted(p.stem for p in (cdir / "images").glob("Town03*.jpg"))[0], st)
    assert fr.town == "Town03" and fr.image.shape == (380, 640, 3)
    assert all(c in ("red", "yellow", "green") for c, _ in fr.boxes)


def _build_without_and_with(tmp_path, **extra) -> tuple[dict, dict]:
    """The stats of two small builds, under tmp_path/a without and tmp_path/b with the ``extra`` fields."""
    base = dict(seed=5, negative_tiles=0, variants_per_frame=1)
    return (ds.build_dataset(tmp_path / "a", ds.DatasetConfig(**base), limit_frames=12),
            ds.build_dataset(tmp_path / "b", ds.DatasetConfig(**base, **extra), limit_frames=12))


def _files(root, kind: str, split: str) -> dict:
    return {p.name: p.read_bytes() for p in (root / kind / split).iterdir()}


@needs_data
def test_real_lights_join_the_training_tiles_only_when_asked(tmp_path):
    without, with_heads = _build_without_and_with(tmp_path, real_lights_per_frame=(2,))
    assert "tl_real" not in without["sign_origins"]["train"]
    assert with_heads["sign_origins"]["train"]["tl_real"] >= 12
    lights = lambda st: sum(st["boxes"]["train"][s] for s in ("red", "yellow", "green"))  # noqa: E731
    assert lights(with_heads) > lights(without)
    # the heads come from a generator of their own: the first frame's signs are pasted as before
    first = sorted((tmp_path / "a" / "labels" / "train").glob("Town01*_v0_t0.txt"))[0].name
    signs = lambda root: [line for line in (root / "labels" / "train" / first).read_text().splitlines()  # noqa: E731
                          if int(line.split()[0]) >= 4]
    assert signs(tmp_path / "a") == signs(tmp_path / "b")


@needs_data
@pytest.mark.parametrize("field, value, origin", [("distractors_per_frame", (3,), "distractor"),
                                                  ("windows_per_frame", (3,), "window"),
                                                  ("low_res_p", 1.0, "low_res"),
                                                  ("sign_exposure_p", 1.0, "exposed_to_scene"),
                                                  ("camera_corruption_p", 1.0, "corrupted")])
def test_pixel_only_options_change_pixels_never_labels(tmp_path, field, value, origin):
    without, with_fakes = _build_without_and_with(tmp_path, **{field: value})
    assert origin not in without["sign_origins"]["train"]
    assert with_fakes["sign_origins"]["train"][origin] >= 12
    assert with_fakes["boxes"] == without["boxes"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert _files(a, "labels", "train") == _files(b, "labels", "train")
    before, after = _files(a, "images", "train"), _files(b, "images", "train")
    assert before.keys() == after.keys() and any(before[k] != after[k] for k in before)
    assert _files(a, "images", "val") == _files(b, "images", "val")  # the held-out town is never touched


@pytest.mark.parametrize("factor, blurred", [(1.0, False), (0.75, True), (0.4, True)])
def test_low_res_keeps_the_tile_size_and_spreads_a_thin_head(factor, blurred):
    tile = np.zeros((64, 64, 3), np.uint8)
    tile[20:40, 31:33] = 255  # a bright head two pixels wide
    out = ds.low_res(tile, factor)
    assert out.shape == tile.shape and out.dtype == np.uint8
    lit_columns = int((out[30].max(axis=1) > 32).sum())
    assert (lit_columns > 2) == blurred and (np.array_equal(out, tile)) != blurred


@pytest.mark.parametrize("settings, expected", [
    ([], {}),
    (["distractors_per_frame=[0, 1, 2]"], {"distractors_per_frame": (0, 1, 2)}),
    (["windows_per_frame=[1, 2]"], {"windows_per_frame": (1, 2)}),
    (["real_lights_per_frame=[0, 1, 2]"], {"real_lights_per_frame": (0, 1, 2)}),
    (["downscale_p=0.3", "variants_per_frame=3"], {"downscale_p": 0.3, "variants_per_frame": 3}),
    (["upscale_range=[1.2, 1.8]", "rare_state_centre=true"], {"upscale_range": (1.2, 1.8), "rare_state_centre": True}),
    (["low_res_p=0.25", "low_res_range=[0.5, 0.7]"], {"low_res_p": 0.25, "low_res_range": (0.5, 0.7)}),
    (["sign_exposure_p=0.5", "sign_exposure_ratio=[1.2, 2.0]"],
     {"sign_exposure_p": 0.5, "sign_exposure_ratio": (1.2, 2.0)}),
    (["camera_corruption_p=0.3", "camera_corruption_kinds=[noise, haze]"],
     {"camera_corruption_p": 0.3, "camera_corruption_kinds": ("noise", "haze")}),
])
def test_dataset_config_from_settings(settings, expected):
    cfg = ds.dataset_config(3, {"tile": 320}, settings, data_root="/data")
    assert cfg.seed == 3 and cfg.tile == 320 and cfg.data_root == "/data"
    for key, value in expected.items():
        assert getattr(cfg, key) == value


def test_an_unknown_camera_corruption_kind_is_refused_before_building(tmp_path):
    with pytest.raises(ValueError, match=r"camera_corruption_kinds: unknown \['fog'\]; known: noise"):
        ds.build_dataset(tmp_path / "ds", ds.DatasetConfig(camera_corruption_kinds=("noise", "fog")), limit_frames=1)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("setting", ["seed=4", "no_such_field=1", "downscale_p", "tile=[1"])
def test_dataset_config_refuses_bad_settings(setting):
    with pytest.raises(ValueError, match="dataset setting"):
        ds.dataset_config(0, None, [setting])


@needs_data
def test_shrunk_tiles_keep_most_lights_above_the_floor(tmp_path):
    """Every object tile shrunk: the centre light is kept at downscale_min_px or more (other lights in a tile
    may be smaller, so the check is on the share)."""
    cfg = ds.DatasetConfig(seed=1, negative_tiles=0, variants_per_frame=1, upscale_p=0.0, downscale_p=1.0,
                           light_centre_p=1.0, signs_per_frame=(0,))
    ds.build_dataset(tmp_path / "ds", cfg, limit_frames=40)
    heights = []
    for f in (tmp_path / "ds" / "labels" / "train").glob("*.txt"):
        heights += [float(line.split()[4]) * cfg.tile for line in f.read_text().splitlines()
                    if int(line.split()[0]) < 3]
    assert heights
    assert sum(h >= cfg.downscale_min_px - 0.5 for h in heights) / len(heights) > 0.5


@needs_data
def test_rare_state_centre_puts_more_yellow_heads_in_the_tiles(tmp_path):
    counts = {}
    for centre in (False, True):
        cfg = ds.DatasetConfig(seed=0, negative_tiles=0, variants_per_frame=1, signs_per_frame=(0,),
                               rare_state_centre=centre)
        counts[centre] = ds.build_dataset(tmp_path / f"ds_{centre}", cfg)["boxes"]["train"]["yellow"]
    assert counts[True] > counts[False] > 0


@pytest.mark.parametrize("argv", [["--val-variants", "--val-scales", "0"], ["--val-scales", "-1", "--val-variants"],
                                  ["--val-variants", "--val-scales", "5"]])
def test_bad_val_scales_are_a_usage_error(tmp_path, argv, capsys):
    with pytest.raises(SystemExit) as e:
        ds.main([str(tmp_path / "ds"), *argv])
    assert e.value.code == 2 and "--val-scales" in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()  # refused before anything was built


@pytest.mark.parametrize("argv", [["--val-scales", "0.75"], ["--val-corruptions", "noise"],
                                  ["--val-scales", "0.5", "--val-corruptions", "all:3"]])
def test_held_out_set_choices_without_val_variants_are_a_usage_error(tmp_path, argv, capsys):
    with pytest.raises(SystemExit) as e:
        ds.main([str(tmp_path / "ds"), *argv])
    assert e.value.code == 2 and "add --val-variants" in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()  # refused before anything was built, not silently without those sets


@needs_data
def test_yellow_relight_turns_training_heads_yellow_and_leaves_the_held_out_town(tmp_path):
    without, relit = _build_without_and_with(tmp_path, yellow_relight_p=1.0)
    assert "relit_yellow" not in without["sign_origins"]["train"]
    assert relit["sign_origins"]["train"]["relit_yellow"] >= 2
    before, after = without["boxes"]["train"], relit["boxes"]["train"]
    assert after["yellow"] > before["yellow"] and after["red"] + after["green"] < before["red"] + before["green"]
    assert _files(tmp_path / "a", "images", "val") == _files(tmp_path / "b", "images", "val")
    assert _files(tmp_path / "a", "labels", "val") == _files(tmp_path / "b", "labels", "val")


@needs_data
def test_panorama_composites_are_cut_from_the_rig_panorama_and_leave_the_held_out_town(tmp_path):
    base = dict(seed=5, negative_tiles=0, variants_per_frame=1, upscale_p=0.0)  # every tile at its frame's scale
    without, with_panoramas = (ds.build_dataset(tmp_path / "a", ds.DatasetConfig(**base), limit_frames=12),
                               ds.build_dataset(tmp_path / "b", ds.DatasetConfig(**base, panorama_p=1.0),
                                                limit_frames=12))
    assert "panorama" not in without["sign_origins"]["train"]
    assert with_panoramas["sign_origins"]["train"]["panorama"] >= 12  # every training composite
    a, b = tmp_path / "a", tmp_path / "b"
    before, after = _files(a, "images", "train"), _files(b, "images", "train")
    assert before.keys() == after.keys() and all(before[k] != after[k] for k in before)
    # the same tiles' objects, up to 1.6x as tall (less off-axis, or where a tile edge cuts them)
    heights = lambda root: np.median([float(line.split()[4]) for p in (root / "labels" / "train").glob("*.txt")  # noqa: E731
                                      for line in p.read_text().splitlines()])
    assert heights(b) > 1.2 * heights(a)
    assert _files(a, "images", "val") == _files(b, "images", "val")  # the held-out town is never touched
    assert _files(a, "labels", "val") == _files(b, "labels", "val")
