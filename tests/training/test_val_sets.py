"""The extra held-out sets of a built dataset: one sign origin, real heads with their origins, resized frames,
frames side by side (each built into one small dataset shared by the tests, see conftest)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from training_helpers import read_labels
from tls_assist.training import dataset as ds
from tls_assist.training import corruptions
from tls_assist.training import val_sets as vs
from tls_assist.types import ALL_CLASSES


@pytest.mark.parametrize("origin, has_speed_90", [("gtsrb", False), ("icon", True)])
def test_val_variant_uses_one_sign_origin(small_builds, origin, has_speed_90):
    a, _, _, _ = small_builds
    out = vs.build_val_variant(a, origin, ds.DatasetConfig(seed=5))
    assert out["images"] == 184  # every Town02 frame
    assert (out["boxes"]["speed_90"] > 0) == has_speed_90  # GTSRB has no speed_90
    assert all(p.name.startswith("Town02") for p in (a / "images" / f"val_{origin}").glob("*.jpg"))
    assert yaml.safe_load((a / f"data_val_{origin}.yaml").read_text())["val"] == f"images/val_{origin}"


def test_real_light_variant_holds_the_test_split_heads_with_their_origins(small_builds):
    a, _, _, _ = small_builds
    out = vs.build_val_variant(a, "tl_real", ds.DatasetConfig(seed=5))
    assert out["images"] == 184
    assert sum(out["boxes"][s] for s in ("stop", "yield", "speed_30", "speed_60", "speed_90")) == 0  # lights only
    pasted = 0
    for label in sorted((a / "labels" / "val_tl_real").glob("*.txt")):
        lines = label.read_text().splitlines()
        origins = (a / "origins" / "val_tl_real" / label.name).read_text().split()
        assert len(origins) == len(lines) and set(origins) <= {"carla", "tl_real"}
        pasted += origins.count("tl_real")
        assert all(ALL_CLASSES[int(line.split()[0])] in ("red", "yellow", "green") for line in lines)
    assert pasted >= 184  # one to three heads per frame


@pytest.mark.parametrize("scale, source, split", [(0.5, "val", "val_x0.5"), (0.75, "val", "val_x0.75"),
                                                  (0.5, "val_tl_real", "val_tl_real_x0.5")])
def test_scaled_variant_resizes_the_frames_and_keeps_the_labels(small_builds, scale, source, split):
    a = small_builds[0]
    if source != "val":
        vs.build_val_variant(a, "tl_real")
    info = vs.build_scaled_variant(a, scale, source)
    assert info["split"] == split and info["images"] == len(list((a / "images" / source).glob("*.jpg")))
    for src in sorted((a / "images" / source).glob("*.jpg")):
        full, small = cv2.imread(str(src)), cv2.imread(str(a / "images" / split / src.name))
        assert small.shape[:2] == (round(full.shape[0] * scale), round(full.shape[1] * scale))
    assert read_labels(a, split) == read_labels(a, source)
    if source != "val":  # the origins too: the evaluation scores the real heads apart
        origins = sorted((a / "origins" / source).glob("*.txt"))
        assert origins and all((a / "origins" / split / o.name).read_text() == o.read_text() for o in origins)
    assert yaml.safe_load((a / f"data_{split}.yaml").read_text())["val"] == f"images/{split}"


def test_paired_variant_puts_two_frames_side_by_side_with_both_labels(small_builds):
    a = small_builds[0]
    frames = sorted((a / "images" / "val").glob("*.jpg"))
    info = vs.build_paired_variant(a, "val")
    assert info["split"] == "val_pairs" and info["images"] == len(frames) // 2
    left, right = frames[0], frames[1]
    pair = cv2.imread(str(a / "images" / "val_pairs" / f"{left.stem}__{right.stem}.png"))
    first, second = cv2.imread(str(left)), cv2.imread(str(right))
    assert pair.shape == (first.shape[0], 2 * first.shape[1], 3)
    assert np.array_equal(pair[:, :first.shape[1]], first) and np.array_equal(pair[:, first.shape[1]:], second)
    labels = {name: [[float(v) for v in line.split()] for line in text.splitlines()]
              for name, text in {**read_labels(a, "val"), **read_labels(a, "val_pairs")}.items()}
    expected = [[c, x / 2, y, w / 2, h] for c, x, y, w, h in labels[f"{left.stem}.txt"]] + \
        [[c, (x + 1) / 2, y, w / 2, h] for c, x, y, w, h in labels[f"{right.stem}.txt"]]
    assert expected and np.allclose(labels[f"{left.stem}__{right.stem}.txt"], expected, atol=1e-5)
    assert yaml.safe_load((a / "data_val_pairs.yaml").read_text())["val"] == "images/val_pairs"


def test_panorama_variant_is_the_pipeline_panorama_with_the_boxes_carried(small_builds):
    a = small_builds[0]
    vs.build_val_variant(a, "tl_real")
    for source in ("val", "val_tl_real"):
        info = vs.build_panorama_variant(a, source)
        split = f"{source}_panorama"
        frames = sorted((a / "images" / source).glob("*.jpg"))
        assert info["split"] == split and info["images"] == len(frames) and info["fov_deg"] == 90.0
        pano = cv2.imread(str(a / "images" / split / f"{frames[0].stem}.png"))
        assert pano.shape == (720, 1280, 3)
        before, after = read_labels(a, source), read_labels(a, split)
        assert sum(len(t.splitlines()) for t in after.values()) + info["left_out"] == \
            sum(len(t.splitlines()) for t in before.values())
        for name, text in after.items():  # same classes in the same order, each box up to 1.57x as tall
            old = [line.split() for line in before[name].splitlines()]
            new = [line.split() for line in text.splitlines()]
            if not info["left_out"]:
                assert [r[0] for r in new] == [r[0] for r in old]
                for o, n in zip(old, new):  # the cylinder shortens off-axis objects, by 1/sqrt(2) at 45 degrees
                    grown = float(n[4]) * 720 / (float(o[4]) * 380)
                    assert 0.69 * 503.46 / 320 <= grown <= 1.1 * 503.46 / 320  # a box bends: a bit taller
        if source == "val_tl_real":  # the origins travel with their boxes
            for o in (a / "origins" / split).glob("*.txt"):
                assert len(o.read_text().splitlines()) == len(after[o.name].splitlines())
        assert yaml.safe_load((a / f"data_{split}.yaml").read_text())["val"] == f"images/{split}"


def test_frames_of_two_sizes_cannot_be_paired_and_say_which(tmp_path):
    for name, width in (("a", 640), ("b", 320)):
        (tmp_path / "images" / "val").mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(tmp_path / "images" / "val" / f"{name}.jpg"), np.zeros((380, width, 3), np.uint8))
    with pytest.raises(ValueError, match="a.jpg and b.jpg differ in size"):
        vs.build_paired_variant(tmp_path, "val")


def test_the_dataset_command_says_when_the_extra_sets_fail(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(ds, "build_dataset", lambda out, cfg: {"images": {}, "boxes": {}, "light_states_all_frames": {}})

    def unpairable(*args, **kwargs):
        raise ValueError("a.jpg and b.jpg differ in size; cannot put them side by side")

    monkeypatch.setattr(vs, "build_val_variants", unpairable)
    assert ds.main([str(tmp_path / "ds"), "--val-variants"]) == 1
    err = capsys.readouterr().err
    assert "could not be written (a.jpg and b.jpg differ in size" in err and "the dataset itself is complete" in err


def test_corrupted_variant_is_the_frames_under_one_corruption_with_the_labels(small_builds):
    a = small_builds[0]
    frames = sorted((a / "images" / "val").glob("*.jpg"))
    info = vs.build_corrupted_variant(a, "haze", 3, "val", seed=0)
    assert info == {"split": "val_haze3", "images": len(frames), "corruption": "haze", "severity": 3,
                    "parameter": 0.45}
    for index, src in enumerate(frames):
        clean = cv2.imread(str(src))
        hazy = cv2.imread(str(a / "images" / "val_haze3" / f"{src.stem}.png"))
        expected = corruptions.CORRUPTIONS["haze"](clean, 3, corruptions.corruption_seed(0, "haze", 3, index))
        assert np.array_equal(hazy, expected)  # PNG: the corruption and nothing else
    assert read_labels(a, "val_haze3") == read_labels(a, "val")
    assert yaml.safe_load((a / "data_val_haze3.yaml").read_text())["val"] == "images/val_haze3"


def test_the_dataset_command_refuses_an_unknown_corruption(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        ds.main([str(tmp_path / "ds"), "--val-variants", "--val-corruptions", "fog"])
    assert stop.value.code == 2
    assert "--val-corruptions: unknown corruption 'fog'" in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()  # refused before anything is built
