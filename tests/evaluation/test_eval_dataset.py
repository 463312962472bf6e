"""The evaluation-set reader on tiny datasets written in tmp_path."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tls_assist.errors import InputError
from tls_assist.evaluation.dataset import label_path_for, load_dataset, map_classes, read_label_file
from tls_assist.types import ALL_CLASSES

W, H = 64, 48


def write_image(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((H, W, 3), 90, np.uint8))


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


@pytest.fixture
def yolo(tmp_path: Path) -> Path:
    """A data.yaml whose ids differ from the model's order, with an unquoted off and an unknown class."""
    root = tmp_path / "ds"
    for split, stems in (("val", ["a", "b", "c"]), ("val_tiles", ["t"])):
        for s in stems:
            write_image(root / "images" / split / f"{s}.jpg")
    write(root / "labels/val/a.txt", "0 0.5 0.5 0.25 0.5\n2 0.25 0.25 0.125 0.25\n")  # stop, red
    write(root / "labels/val/b.txt", "1 0.5 0.5 0.5 0.5\n3 0.1 0.1 0.1 0.1\n")  # off, traffic_sign
    # c has no label file: an image without objects
    write(root / "labels/val_tiles/t.txt", "4 0.5 0.5 0.5 0.5\n")
    # 'off' unquoted: YAML reads it as False; the relative path is read from the YAML's folder
    write(root / "data.yaml", "path: .\ntrain: images/train\nval: images/val\n"
          "names:\n  0: stop\n  1: off\n  2: red\n  3: traffic_sign\n  4: Speed-30\n")
    return root / "data.yaml"


def test_reads_split_names_and_pixel_boxes(yolo):
    ds = load_dataset(yolo, "val")
    assert ds.names == ["stop", "off", "red", "traffic_sign", "speed_30"]
    assert [s.image_path.name for s in ds] == ["a.jpg", "b.jpg", "c.jpg"]
    rgb, boxes = ds.samples[0].load()
    assert rgb.shape == (H, W, 3)
    np.testing.assert_allclose(boxes, [[24, 12, 40, 36], [12, 6, 20, 18]])
    assert ds.samples[0].cls.tolist() == [0, 2]
    assert len(ds.samples[2].cls) == 0 and ds.samples[2].label_path is None


def test_split_that_is_not_a_key_is_a_folder(yolo):
    ds = load_dataset(yolo, "val_tiles")
    assert [s.image_path.name for s in ds] == ["t.jpg"] and ds.samples[0].cls.tolist() == [4]
    with pytest.raises(InputError, match="neither a key"):
        load_dataset(yolo, "test")


def test_classes_map_by_name_onto_the_model(yolo):
    ds = load_dataset(yolo, "val")
    cmap = map_classes(ds, ALL_CLASSES)
    # the generic traffic_sign gets a ground-truth-only class after the model's nine
    assert cmap.to_model.tolist() == [ALL_CLASSES.index("stop"), ALL_CLASSES.index("off"),
                                      ALL_CLASSES.index("red"), len(ALL_CLASSES), ALL_CLASSES.index("speed_30")]
    assert cmap.eval_classes == [*ALL_CLASSES, "traffic_sign"]
    assert cmap.unmapped == {} and cmap.generic == {"traffic_sign": 1}
    assert "yellow" in cmap.absent and "red" not in cmap.absent
    assert "yield" not in cmap.absent  # a sign family with generic boxes: scored by family, not absent
    assert any("traffic_sign boxes name no sign type (1 boxes)" in n for n in cmap.notes())


@pytest.mark.parametrize("names, to_model, generic, unmapped", [
    # the CARLA data pack's classes: vehicles dropped, lights and signs by family
    (["vehicle", "bike", "motobike", "traffic_light", "traffic_sign"], [-1, -1, -1, 9, 10],
     {"traffic_light": 1, "traffic_sign": 1}, {"vehicle": 1, "bike": 1, "motobike": 1}),
    # other datasets' spellings: COCO's "traffic light" / "stop sign", a speed-limit name
    (["traffic light", "stop sign", "speed_limit_60", "give-way"], [9, 4, 7, 5], {"traffic_light": 1}, {}),
    (["TrafficLight", "sign"], [9, 10], {"traffic_light": 1, "traffic_sign": 1}, {}),
])
def test_other_datasets_names_and_generic_families(tmp_path, names, to_model, generic, unmapped):
    root = tmp_path / "ds"
    write_image(root / "images" / "val" / "a.jpg")
    write(root / "labels/val/a.txt", "".join(f"{i} 0.5 0.5 0.2 0.2\n" for i in range(len(names))))
    write(root / "data.yaml", "path: .\nval: images/val\nnames:\n" + "".join(f"  {i}: {n}\n" for i, n in enumerate(names)))
    cmap = map_classes(load_dataset(root / "data.yaml", "val"), ALL_CLASSES)
    assert cmap.to_model.tolist() == to_model
    assert cmap.generic == generic and cmap.unmapped == unmapped
    assert cmap.eval_classes == [*ALL_CLASSES, *generic]


def test_a_generic_family_the_model_lacks_is_not_scored(yolo):
    """A signs-only model has no light family: traffic_light boxes are dropped, not scored."""
    ds = load_dataset(yolo, "val")
    ds.names[3] = "traffic_light"
    cmap = map_classes(ds, ["stop", "speed_30"])
    assert cmap.generic == {} and cmap.unmapped == {"off": 1, "red": 1, "traffic_light": 1}
    assert cmap.to_model[3] == -1


def test_no_shared_class_is_an_error(yolo):
    with pytest.raises(InputError, match="matched by name"):
        map_classes(load_dataset(yolo, "val"), ["car", "bus"])


def test_class_id_outside_names_is_an_error(yolo):
    write(yolo.parent / "labels/val/c.txt", "7 0.5 0.5 0.1 0.1\n")
    with pytest.raises(InputError, match="class id 7"):
        map_classes(load_dataset(yolo, "val"), ALL_CLASSES)


@pytest.mark.parametrize("text, cls, box", [
    ("3 0.5 0.5 0.2 0.4\n", [3], [[0.5, 0.5, 0.2, 0.4]]),
    ("1 0.1 0.2 0.3 0.2 0.3 0.6 0.1 0.6\n", [1], [[0.2, 0.4, 0.2, 0.4]]),  # polygon -> its bounding box
    ("\n\n", [], np.zeros((0, 4))),
    # exporters round: a whole class id written as a float, a box touching the border a hair outside [0, 1]
    ("2.0 1.0004 -0.0004 0.2 0.4\n", [2], [[1.0004, -0.0004, 0.2, 0.4]]),
])
def test_label_rows(tmp_path, text, cls, box):
    c, b = read_label_file(write(tmp_path / "x.txt", text))
    assert c.tolist() == cls
    np.testing.assert_allclose(b, box)


@pytest.mark.parametrize("text", ["0 0.5 0.5\n", "a b c d e\n", "nan 0.5 0.5 0.1 0.1\n", "inf 0.5 0.5 0.1 0.1\n",
                                  "3.7 0.5 0.5 0.1 0.1\n", "0 0.5 0.5 0.1 1.002\n", "0 0.5 nan 0.1 0.1\n"])
def test_bad_label_rows_name_file_and_line(tmp_path, text):
    with pytest.raises(InputError, match=r"x\.txt:1: .*a YOLO label line is 'cls xc yc w h'"):
        read_label_file(write(tmp_path / "x.txt", text))


def test_a_label_file_that_is_not_utf8_is_named(tmp_path):
    path = tmp_path / "x.txt"
    path.write_bytes(b"0 0.5 0.5 0.1 0.1 \xff\n")
    with pytest.raises(InputError, match=r"label file .*x\.txt is not UTF-8 text \(byte 18\): save it as UTF-8"):
        read_label_file(path)


@pytest.mark.parametrize("damage, message", [
    (lambda im: im.write_bytes(b"not a jpeg"), r"cannot read image .*a\.jpg .*: replace it with a good copy, or "
                                               r"remove it and its label file .*a\.txt from the dataset"),
    (lambda im: im.unlink(), r"image .*a\.jpg of the dataset does not exist: restore it, or remove it from the "
                             r"split's image list and its label file .*a\.txt"),
])
def test_an_unreadable_image_says_what_to_do(yolo, damage, message):
    sample = load_dataset(yolo, "val").samples[0]
    damage(sample.image_path)
    with pytest.raises(InputError, match=message):
        sample.load()


def test_label_path_rule():
    assert label_path_for(Path("/d/images/val/x.jpg")) == Path("/d/labels/val/x.txt")
    assert label_path_for(Path("/d/frames/x.png")) == Path("/d/frames/x.txt")


def test_folder_with_classes_txt(tmp_path):
    write_image(tmp_path / "f" / "one.png")
    write(tmp_path / "f/labels/one.txt", "1 0.5 0.5 0.5 0.5\n")
    write(tmp_path / "f/classes.txt", "yield\nstop\n")
    ds = load_dataset(tmp_path / "f")
    assert ds.names == ["yield", "stop"] and ds.samples[0].cls.tolist() == [1]
    assert load_dataset(tmp_path / "f", names=["red", "green"]).names == ["red", "green"]


def test_folder_without_names_uses_tls_assist_order(tmp_path):
    write_image(tmp_path / "images" / "val" / "z.jpg")
    ds = load_dataset(tmp_path)
    assert ds.names == list(ALL_CLASSES) and any("class order" in n for n in ds.notes)


def test_image_list_split_and_origins(tmp_path):
    root = tmp_path / "ds"
    write_image(root / "images/val/a.jpg")
    write(root / "labels/val/a.txt", "0 0.5 0.5 0.2 0.2\n0 0.2 0.2 0.1 0.1\n")
    write(root / "origins/val/a.txt", "icon\ngtsrb\n")
    write(root / "val.txt", "./images/val/a.jpg\n")
    write(root / "data.yaml", 'path: .\nval: val.txt\nnames: ["stop"]\n')
    ds = load_dataset(root / "data.yaml")
    assert ds.samples[0].origins == ["icon", "gtsrb"]
    write(root / "origins/val/a.txt", "icon\n")
    with pytest.raises(InputError, match="origin lines"):
        load_dataset(root / "data.yaml")


def test_not_a_dataset(tmp_path):
    with pytest.raises(InputError, match="data.yaml"):
        load_dataset(tmp_path / "missing.yaml")
    write(tmp_path / "bad.yaml", "just: text\n")
    with pytest.raises(InputError, match="not an Ultralytics data.yaml"):
        load_dataset(tmp_path / "bad.yaml")
