"""Crops for the sign classifier: positives per labelled sign, backgrounds from lights, hard negatives and
random boxes (no torch needed for this part)."""

import shutil

import cv2
import numpy as np

from pathlib import Path

import pytest

from tls_assist.errors import ModelError
from tls_assist.training.crop_classifier import (CROP_SIZE, FAMILIES, POLE_HEIGHTS, POLE_WIDTHS, _on_its_pole,
                                                 _part, collect_crops, confusion, real_light_crops)
from tls_assist.training.dataset import default_data_root
from tls_assist.types import ALL_CLASSES, Detection

CLASSES = FAMILIES["signs"]
DATA = Path(default_data_root())


class OneFalseAlarm:
    """The detector of hard-negative mining: one sign false alarm far from any label, one on the label."""

    def detect(self, image):
        return [Detection("stop", 0.3, (5, 5, 25, 25)), Detection("yield", 0.9, (200, 100, 230, 130))]


def one_image_dataset(tmp_path, rgb, label_lines):
    """images/ and labels/ holding one RGB image and its YOLO label lines."""
    images, labels = tmp_path / "images", tmp_path / "labels"
    images.mkdir()
    labels.mkdir()
    cv2.imwrite(str(images / "a.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    (labels / "a.txt").write_text(label_lines)
    return images, labels


def light_and_sign_dataset(tmp_path):
    """One grey 640 x 380 frame with a red light at x 315..327, y 70..100 and a yield sign at x 485..515,
    y 185..215."""
    return one_image_dataset(
        tmp_path, np.full((380, 640, 3), 90, np.uint8),
        f"{ALL_CLASSES.index('red')} {321 / 640} {85 / 380} {12 / 640} {30 / 380}\n"
        f"{ALL_CLASSES.index('yield')} {500 / 640} {200 / 380} {30 / 640} {30 / 380}\n")


def test_collect_crops_labels_every_source(tmp_path, example_frames):
    images, labels = tmp_path / "images", tmp_path / "labels"
    images.mkdir()
    labels.mkdir()
    for frame in example_frames[:2]:
        shutil.copy(frame, images / frame.name)
        # a yield sign at (200..230, 100..130) and a red light, in a 640 x 380 frame
        (labels / f"{frame.stem}.txt").write_text(
            f"{ALL_CLASSES.index('yield')} {215 / 640} {115 / 380} {30 / 640} {30 / 380}\n"
            f"{ALL_CLASSES.index('red')} {400 / 640} {50 / 380} {8 / 640} {20 / 380}\n")
    x, y, counts = collect_crops(images, labels, CLASSES, OneFalseAlarm(), np.random.default_rng(0), copies=3,
                                 jitter=0.1)
    assert x.shape[1:] == (3, CROP_SIZE, CROP_SIZE) and len(x) == len(y)
    assert counts["object"] == 6 and counts["other_family"] == 2 and counts["hard_negative"] == 2
    assert (y == CLASSES.index("yield")).sum() == 6
    assert (y == CLASSES.index("background")).sum() == (counts["other_family"] + counts["hard_negative"]
                                                        + counts["random"])
    assert 0.0 <= float(x.min()) and float(x.max()) <= 1.0


def test_light_classifier_crops_leave_off_lights_out(tmp_path, example_frames):
    images, labels = tmp_path / "images", tmp_path / "labels"
    images.mkdir()
    labels.mkdir()
    shutil.copy(example_frames[0], images / example_frames[0].name)
    (labels / f"{example_frames[0].stem}.txt").write_text(
        f"{ALL_CLASSES.index('off')} 0.5 0.2 0.02 0.06\n{ALL_CLASSES.index('green')} 0.3 0.2 0.02 0.06\n"
        f"{ALL_CLASSES.index('stop')} 0.7 0.4 0.05 0.08\n")
    lights = FAMILIES["lights"]
    _, y, counts = collect_crops(images, labels, lights, None, np.random.default_rng(0), copies=2, jitter=0.1)
    assert counts["object"] == 2 and counts["other_family"] == 1  # green twice; the stop sign is background
    assert list(y[:2]) == [lights.index("green")] * 2


def test_light_crops_count_colour_spot_backgrounds(tmp_path):
    image = np.full((120, 200, 3), 90, np.uint8)
    image[60:66, 100:106] = (255, 30, 30)  # a red spot that is no light
    image[10:16, 20:26] = (40, 255, 120)  # a green spot inside the labelled light below
    images, labels = one_image_dataset(
        tmp_path, image, f"{ALL_CLASSES.index('green')} {23 / 200} {20 / 120} {10 / 200} {24 / 120}\n")
    lights = FAMILIES["lights"]
    _, y, counts = collect_crops(images, labels, lights, None, np.random.default_rng(0), copies=1, jitter=0.0,
                                 colour_spots=4)
    assert counts["colour_spot"] == 1 and counts["object"] == 1
    assert (y == lights.index("background")).sum() == counts["random"] + counts["colour_spot"]
    _, _, without = collect_crops(images, labels, lights, None, np.random.default_rng(0), copies=1, jitter=0.0)
    assert "colour_spot" not in without and "window" not in without


def test_light_crops_count_painted_window_backgrounds(tmp_path):
    images, labels = one_image_dataset(tmp_path, np.full((380, 640, 3), 90, np.uint8),
                                       f"{ALL_CLASSES.index('red')} 0.5 0.2 0.02 0.06\n")
    lights = FAMILIES["lights"]
    x, y, counts = collect_crops(images, labels, lights, None, np.random.default_rng(0), copies=1, jitter=0.0,
                                 windows=3)
    assert 1 <= counts["window"] <= 3 and counts["object"] == 1
    assert (y == lights.index("background")).sum() == counts["random"] + counts["window"]
    assert len(x) == len(y)


@pytest.mark.parametrize("asked", [0, 1, 4])
def test_random_backgrounds_per_image_as_asked_and_away_from_objects(tmp_path, asked):
    images, labels = one_image_dataset(tmp_path, np.full((380, 640, 3), 90, np.uint8),
                                       f"{ALL_CLASSES.index('stop')} 0.5 0.5 0.05 0.08\n")
    signs = FAMILIES["signs"]
    _, y, counts = collect_crops(images, labels, signs, None, np.random.default_rng(0), copies=1, jitter=0.0,
                                 random_backgrounds=asked)
    # a box that overlaps the sign is skipped, so at most `asked`; the small sign leaves room for most
    assert (asked - 1 <= counts["random"] <= asked) if asked else (counts["random"] == 0)
    assert (y == signs.index("background")).sum() == counts["random"]


def test_confusion_counts_and_accuracy():
    report = confusion(np.array([0, 0, 1, 5]), np.array([0, 1, 1, 5]), CLASSES)
    assert report["accuracy"] == 0.75
    assert report["per_class"]["stop"] == {"n": 2, "recall": 0.5}
    assert report["per_class"]["speed_30"]["recall"] is None


@pytest.mark.skipif(not (DATA / "tl_crops" / "manifest.csv").is_file(), reason=f"no tl_crops pack under {DATA}")
@pytest.mark.parametrize("split, copies, expected", [
    ("test", 1, {"red": 181, "yellow": 9, "green": 107}),  # the package's own test split: held out
    ("train", 2, {"red": 2 * 723, "yellow": 2 * 35, "green": 2 * 429}),
])
def test_real_light_crops_follow_the_package_split(split, copies, expected):
    classes = FAMILIES["lights"]
    x, y, counts = real_light_crops(DATA, split, classes, np.random.default_rng(0), copies, 0.12)
    assert x.shape == (sum(expected.values()), 3, CROP_SIZE, CROP_SIZE) and counts["real_photo"] == len(y)
    assert {c: int((y == classes.index(c)).sum()) for c in expected} == expected
    assert 0.0 <= float(x.min()) and float(x.max()) <= 1.0


def test_real_light_crops_without_the_pack_say_what_to_do(tmp_path):
    with pytest.raises(ModelError, match="--real-crops none"):
        real_light_crops(tmp_path, "train", FAMILIES["lights"], np.random.default_rng(0), 1, 0.0)


@pytest.mark.parametrize("angle, rgb, expected", [
    (0.0, (1.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    (2 * np.pi / 3, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),  # red turned a third of the way round is green
    (4 * np.pi / 3, (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    (1.0, (0.4, 0.4, 0.4), (0.4, 0.4, 0.4)),  # grey has no hue to turn
])
def test_rotate_hue_turns_colours_about_the_grey_axis(angle, rgb, expected):
    torch = pytest.importorskip("torch", reason="the [train] extra (torch, Ultralytics) is not installed")
    from tls_assist.training.crop_classifier import rotate_hue

    x = torch.tensor(rgb, dtype=torch.float32)[None, :, None, None].repeat(1, 1, 2, 2)
    out = rotate_hue(x, torch.tensor([angle]))
    assert torch.allclose(out[0, :, 0, 0], torch.tensor(expected), atol=1e-5)


class SignOnALight:
    """A detector proposing a sign on the labelled light's lamp and one far from every label."""

    def detect(self, image):
        return [Detection("speed_30", 0.4, (316, 76, 326, 90)), Detection("stop", 0.3, (5, 5, 25, 25))]


@pytest.mark.parametrize("asked, on_light", [(0, None), (1, 1), (4, 4)])
def test_sign_proposals_on_a_light_become_backgrounds_when_asked(tmp_path, asked, on_light):
    images, labels = light_and_sign_dataset(tmp_path)
    _, y, counts = collect_crops(images, labels, CLASSES, SignOnALight(), np.random.default_rng(0), copies=1,
                                 jitter=0.1, random_backgrounds=0, other_family_proposals=asked)
    assert counts["hard_negative"] == 1  # the far proposal, whatever is asked
    assert counts.get("other_family_proposal") == on_light
    assert (y == CLASSES.index("background")).sum() == 1 + 1 + (on_light or 0)  # the light, the far one, these


@pytest.mark.parametrize("family, asked", [("lights", 0), ("lights", 3), ("signs", 2)])
def test_parts_of_other_family_objects_become_backgrounds_inside_them(tmp_path, family, asked):
    images, labels = light_and_sign_dataset(tmp_path)
    classes = FAMILIES[family]
    _, y, counts = collect_crops(images, labels, classes, None, np.random.default_rng(0), copies=1, jitter=0.0,
                                 random_backgrounds=0, other_family_parts=asked)
    assert counts["other_family"] == 1 and counts.get("other_family_part", 0) == asked
    assert (y == classes.index("background")).sum() == 1 + asked
    other = (315, 70, 327, 100) if family == "signs" else (485, 185, 515, 215)
    rng = np.random.default_rng(1)
    for _ in range(20):
        part = _part(other, rng)
        assert other[0] <= part[0] < part[2] <= other[2] and other[1] <= part[1] < part[3] <= other[3]
        assert 0.3 - 1e-9 <= (part[3] - part[1]) / 30 <= 0.8 + 1e-9


@pytest.mark.parametrize("family, asked, made", [("lights", 0, 0), ("lights", 2, 2), ("signs", 2, 0)])
def test_signs_on_their_poles_become_light_backgrounds(tmp_path, family, asked, made):
    images, labels = light_and_sign_dataset(tmp_path)
    classes = FAMILIES[family]
    _, y, counts = collect_crops(images, labels, classes, None, np.random.default_rng(0), copies=1, jitter=0.0,
                                 random_backgrounds=0, other_family_poles=asked)
    assert counts.get("sign_on_pole", 0) == made
    assert (y == classes.index("background")).sum() == 1 + made


def test_a_sign_on_its_pole_is_boxed_like_a_head_below_it():
    sign = (485.0, 185.0, 515.0, 215.0)
    rng = np.random.default_rng(2)
    for _ in range(50):
        x1, y1, x2, y2 = _on_its_pole(sign, rng)
        assert (x1 + x2) / 2 == pytest.approx(500.0)
        assert POLE_WIDTHS[0] - 1e-9 <= (x2 - x1) / 30 <= POLE_WIDTHS[1] + 1e-9
        assert POLE_HEIGHTS[0] - 1e-9 <= (y2 - y1) / 30 <= POLE_HEIGHTS[1] + 1e-9
        assert abs(y1 - 185.0) <= 3.0 + 1e-9 and y2 > 215.0  # from the sign's top down its pole


@pytest.mark.parametrize("dataset, family, out", [
    ("runs/lc/dataset", "lights", "runs/lc/light_classifier.onnx"),
    ("runs/x/dataset", "signs", "runs/x/sign_classifier.onnx"),
])
def test_a_classifier_without_out_is_written_beside_its_dataset(dataset, family, out):
    from tls_assist.config import PACKAGE_DIR
    from tls_assist.training.crop_classifier import default_out

    written = default_out(Path(dataset), family)
    assert written == Path(out)
    assert PACKAGE_DIR / "models" not in written.resolve().parents


@pytest.mark.parametrize("crop_size, context", [(40, 1.25), (24, 2.0), (48, 1.5)])
def test_crops_are_cut_at_the_size_and_context_asked(tmp_path, crop_size, context):
    """A white 20 x 20 light on grey fills 1 / context of each side of its crop, centred."""
    rgb = np.full((380, 640, 3), 90, np.uint8)
    rgb[90:110, 310:330] = 255
    images, labels = one_image_dataset(tmp_path, rgb, f"{ALL_CLASSES.index('red')} {320 / 640} {100 / 380} "
                                                      f"{20 / 640} {20 / 380}\n")
    x, y, _ = collect_crops(images, labels, FAMILIES["lights"], None, np.random.default_rng(0), copies=1, jitter=0.0,
                            random_backgrounds=0, crop_size=crop_size, context=context)
    assert x.shape == (1, 3, crop_size, crop_size) and FAMILIES["lights"][y[0]] == "red"
    white = (x[0].astype(np.float32).min(axis=0) > 0.9).sum(axis=0)  # white pixels per column
    assert white.max() == pytest.approx(crop_size / context, abs=2)
    assert white[crop_size // 2] == white.max()


def test_a_classifier_exported_at_its_own_crop_shape_is_read_so_by_the_pipeline(tmp_path):
    pytest.importorskip("torch", reason="the [train] extra (torch, Ultralytics) is not installed")
    pytest.importorskip("onnx", reason="the [train] extra (torch, Ultralytics) is not installed")
    from tls_assist.detection.crop_classifier import CropClassifier
    from tls_assist.training.crop_classifier import build_net, export

    classes = FAMILIES["lights"]
    export(build_net(len(classes)).eval(), tmp_path / "c.onnx", classes, "lights", crop_size=24, context=2.0)
    classifier = CropClassifier(tmp_path / "c.onnx")
    assert (classifier.size, classifier.context, classifier.classes) == (24, 2.0, list(classes))
    probs = classifier.probabilities(np.full((100, 100, 3), 90, np.uint8), [(40, 30, 50, 60), (0, 0, 10, 10)])
    assert probs.shape == (2, len(classes)) and np.allclose(probs.sum(axis=1), 1.0, atol=1e-5)
