"""Train a crop classifier of :mod:`tls_assist.detection.crop_classifier` (torch, CPU, minutes): one for the
signs (stop, yield, speed limits) and one for the lights (red, yellow, green), each with a ``background`` class.

Usage (the training venv: torch and onnx)::

    tls-assist train-classifier --family signs --dataset runs/tls_cpu/dataset
    tls-assist train-classifier --family lights --dataset runs/tls_cpu/dataset

Crops come from a dataset written by the dataset builder (``images/train`` for training, ``images/val`` = the
held-out town with held-out GTSRB tracks for the report), all cut by the same ``crop_batch`` the pipeline uses:

* every labelled object of the family, several times with the box jittered as much as the detector's boxes are
  off;
* ``background``: the detector's own false alarms of the family on those images (hard negatives: red patches,
  windows, tail lights), with ``other_family_proposals`` > 0 also its proposals of the family on an object of
  the other family (a sign proposed on a traffic light's lit lamp: on the held-out town 3 of the shipped
  stage's 9 sign false alarms), the labelled objects of the other family (with ``other_family_parts`` > 0 also
  boxes on a part of each: a lamp is no sign, a piece of a sign's red rim no light; on the held-out town one
  light false alarm is a red box on half a speed_90; with ``other_family_poles`` > 0, for the light classifier,
  head-shaped boxes from a sign's top down its pole: the detector boxes a small sign on its pole as a red head,
  on the held-out town as the rig's panorama 7 of the 23 light false alarms), random boxes away from any object, and
  (lights, ``colour_spots_per_image``) head-shaped boxes around lamp-coloured spots that are not a labelled
  light (:mod:`tls_assist.training.negatives`): tail lights, windows, hydrants, sign rims, and
  (``windows_per_image``) windows painted into the image, a framed grid of bright panes in any hue. The
  detector's own false alarms are few on the towns it trained on (~200), while a new town brings new ones of
  exactly this kind; ``background_hue_rotation`` turns the hue of that share of the background crops at random
  in training.

The light classifier also learns from real photos (``tl_crops``, the package's train split; its test split is
reported as ``val_real``), so that a real head is not taken for background.

Augmentation imitates what the detector hands over at run time: small signs upscaled (random down-then-up
sampling), blur, brightness / contrast / colour shifts (never the hue: it is the light's state), slight
rotation; never a mirror (digits and the yield triangle are not symmetric). The last epoch is kept (no selection on the held-out set).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from tls_assist.detection.crop_classifier import BACKGROUND, crop_batch
from tls_assist.errors import ModelError
from tls_assist.training.dataset import read_yolo_labels
from tls_assist.training.negatives import colour_spot_boxes, paint_windows
from tls_assist.types import ALL_CLASSES, LIGHT_STATES, SIGN_CLASSES, iou

#: The classes each family's classifier decides between; ``off`` is never labelled in the data, so the light
#: classifier leaves ``off`` detections alone.
FAMILIES: dict[str, tuple[str, ...]] = {"signs": SIGN_CLASSES + (BACKGROUND,),
                                        "lights": ("red", "yellow", "green", BACKGROUND)}
CROP_SIZE = 40
CONTEXT = 1.25  # crop side = 1.25 x the box's longer side: the sign's rim and a little of what surrounds it
JITTER = 0.12  # centre shift and scale change, as a share of the box side
POSITIVE_COPIES = 4
MIN_CROP_SIZE = 8  # three 2x poolings leave a 1x1 map
MAX_CONTEXT = 4.0  # beyond it a 10 px head is a speck in a crop of its street
REAL_COPIES = 2  # each real photo twice (once jittered): ~1/3 of the light positives, CARLA keeps the majority
RECIPE = {"crop_size": CROP_SIZE, "context": CONTEXT, "jitter": JITTER, "positive_copies": POSITIVE_COPIES,
          "epochs": 14, "batch": 128, "lr": 2e-3, "weight_decay": 1e-4, "hard_negative_conf": 0.05,
          "random_backgrounds_per_image": 1, "colour_spots_per_image": 0, "windows_per_image": 0,
          "background_hue_rotation": 0.0, "other_family_proposals": 0, "other_family_parts": 0,
          "other_family_poles": 0}
#: A part of an object: each side this share of the object's, drawn uniformly.
PART_SIDES = (0.3, 0.8)
#: A sign on its pole boxed as a head: the box's height in sign heights, and its width in sign widths (uniform).
POLE_HEIGHTS = (1.8, 3.0)
POLE_WIDTHS = (0.8, 1.2)


def _read_labels(path: Path, w: int, h: int) -> list[tuple[str, tuple[float, float, float, float]]]:
    """A label file's boxes as (class name, float pixel box); sub-pixel boxes, unlike the builder's masks."""
    return [(ALL_CLASSES[c], ((xc - bw / 2) * w, (yc - bh / 2) * h, (xc + bw / 2) * w, (yc + bh / 2) * h))
            for c, (xc, yc, bw, bh) in read_yolo_labels(path) if 0 <= c < len(ALL_CLASSES)]


def _jitter(box, rng: np.random.Generator, amount: float):
    x1, y1, x2, y2 = box
    side = max(x2 - x1, y2 - y1)
    dx, dy = rng.uniform(-amount, amount, 2) * side
    s = math.exp(rng.uniform(-amount, amount))
    cx, cy, hw, hh = (x1 + x2) / 2 + dx, (y1 + y2) / 2 + dy, (x2 - x1) * s / 2, (y2 - y1) * s / 2
    return (cx - hw, cy - hh, cx + hw, cy + hh)


def _part(box, rng: np.random.Generator) -> tuple[float, float, float, float]:
    """A box on a random part of ``box``: each side ``PART_SIDES`` of the object's, anywhere inside it."""
    x1, y1, x2, y2 = box
    w, h = (x2 - x1) * rng.uniform(*PART_SIDES), (y2 - y1) * rng.uniform(*PART_SIDES)
    x, y = x1 + rng.uniform(0, x2 - x1 - w), y1 + rng.uniform(0, y2 - y1 - h)
    return (x, y, x + w, y + h)


def _on_its_pole(box, rng: np.random.Generator) -> tuple[float, float, float, float]:
    """A head-shaped box around a sign and the pole below it: the sign's width, from its top down."""
    x1, y1, x2, y2 = box
    cx, w = (x1 + x2) / 2, (x2 - x1) * rng.uniform(*POLE_WIDTHS)
    top = y1 - rng.uniform(-0.1, 0.1) * (y2 - y1)
    return (cx - w / 2, top, cx + w / 2, top + (y2 - y1) * rng.uniform(*POLE_HEIGHTS))


def collect_crops(images_dir: Path, labels_dir: Path, classes: Sequence[str], detector, rng: np.random.Generator,
                  copies: int, jitter: float, colour_spots: int = 0, windows: int = 0,
                  random_backgrounds: int = RECIPE["random_backgrounds_per_image"],
                  other_family_proposals: int = RECIPE["other_family_proposals"],
                  other_family_parts: int = RECIPE["other_family_parts"],
                  other_family_poles: int = RECIPE["other_family_poles"], crop_size: int = CROP_SIZE,
                  context: float = CONTEXT) -> tuple[np.ndarray, np.ndarray, dict]:
    """(N, 3, S, S) float16 crops (S = ``crop_size``, each ``context`` times its box's longer side), (N,)
    indices into ``classes`` (whose last entry is ``background``), and counts of where they came from.
    ``other_family_proposals``: background crops (the first as proposed, the rest jittered) per detector
    proposal of the family that lies on an object of the other family only. ``other_family_parts``: background
    crops per labelled object of the other family, each of a random part of it (:func:`_part`).
    ``other_family_poles``: background crops per labelled sign, for the light classifier, each of the sign and
    its pole boxed as a head (:func:`_on_its_pole`)."""
    family = set(classes) - {BACKGROUND}
    background = list(classes).index(BACKGROUND)
    crops, labels = [], []
    counts = {"object": 0, "hard_negative": 0, "other_family": 0, "random": 0}
    if colour_spots:
        counts["colour_spot"] = 0
    if windows:
        counts["window"] = 0
    if other_family_proposals:
        counts["other_family_proposal"] = 0
    if other_family_parts:
        counts["other_family_part"] = 0
    poles = other_family_poles if family <= set(LIGHT_STATES) else 0
    if poles:
        counts["sign_on_pole"] = 0
    files = sorted(p for p in images_dir.iterdir() if p.suffix.lower() in (".jpg", ".png"))
    if not files:
        raise ModelError(f"no images in {images_dir}")
    for path in files:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            continue
        image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        h, w = image.shape[:2]
        gt = _read_labels(labels_dir / f"{path.stem}.txt", w, h)
        # an `off` light is neither a positive nor a background of the light classifier
        mine = [(c, b) for c, b in gt if c in family]
        others = [(c, b) for c, b in gt if c not in family and not (c in LIGHT_STATES and family <= set(LIGHT_STATES))]
        boxes, cls = [], []
        for name, box in mine:
            for k in range(copies):
                boxes.append(box if k == 0 else _jitter(box, rng, jitter))
                cls.append(list(classes).index(name))
                counts["object"] += 1
        for _, box in others:
            boxes.append(box)
            cls.append(background)
            counts["other_family"] += 1
            for _ in range(other_family_parts):
                boxes.append(_part(box, rng))
                cls.append(background)
                counts["other_family_part"] += 1
            for _ in range(poles):
                boxes.append(_on_its_pole(box, rng))
                cls.append(background)
                counts["sign_on_pole"] += 1
        if detector is not None:
            for d in detector.detect(image):
                if d.cls not in family:
                    continue
                if all(iou(d.box, b) < 0.2 for _, b in gt):
                    boxes.append(d.box)
                    cls.append(background)
                    counts["hard_negative"] += 1
                elif other_family_proposals and all(iou(d.box, b) < 0.2 for c, b in gt if c in family):
                    for k in range(other_family_proposals):
                        boxes.append(d.box if k == 0 else _jitter(d.box, rng, jitter))
                        cls.append(background)
                        counts["other_family_proposal"] += 1
        for _ in range(random_backgrounds):
            side = float(rng.uniform(10, min(80, h / 2, w / 2)))
            x, y = float(rng.uniform(0, w - side)), float(rng.uniform(0, h - side))
            box = (x, y, x + side, y + side)
            if all(iou(box, b) < 0.05 for _, b in gt):
                boxes.append(box)
                cls.append(background)
                counts["random"] += 1
        for box in colour_spot_boxes(image, [b for c, b in gt if c in LIGHT_STATES], rng, colour_spots):
            boxes.append(box)
            cls.append(background)
            counts["colour_spot"] += 1
        if boxes:
            crops.append(crop_batch(image, boxes, crop_size, context).astype(np.float16))
            labels.extend(cls)
        if windows:
            painted, window_boxes = paint_windows(image, [b for _, b in gt], rng, windows)
            if window_boxes:
                crops.append(crop_batch(painted, window_boxes, crop_size, context).astype(np.float16))
                labels.extend([background] * len(window_boxes))
                counts["window"] += len(window_boxes)
    if not crops:
        raise ModelError(f"no crops from {images_dir}: none of its {len(files)} images could be read, or none "
                         "gave a box; pass a dataset written by `tls-assist train`")
    return np.concatenate(crops), np.array(labels, np.int64), counts


def real_light_crops(data_root: Path, split: str, classes: Sequence[str], rng: np.random.Generator, copies: int,
                     jitter: float, crop_size: int = CROP_SIZE,
                     context: float = CONTEXT) -> tuple[np.ndarray, np.ndarray, dict]:
    """Crops of real traffic-light photos (the ``tl_crops`` pack: tightly cropped heads, ``manifest.csv`` with
    the package's own train / test split), cut like a detection of the whole head."""
    import csv

    root = Path(data_root) / "tl_crops"
    manifest = root / "manifest.csv"
    if not manifest.is_file():
        raise ModelError(f"no {manifest}: point --data-root at the data packs or pass --real-crops none")
    crops, labels = [], []
    with open(manifest, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["package_split"] == split and r["cls"] in classes]
    for row in rows:
        bgr = cv2.imread(str(root / row["file"]), cv2.IMREAD_COLOR)
        if bgr is None:
            continue
        image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        h, w = image.shape[:2]
        boxes = [(0.0, 0.0, float(w), float(h))]
        boxes += [_jitter(boxes[0], rng, jitter) for _ in range(copies - 1)]
        crops.append(crop_batch(image, boxes, crop_size, context).astype(np.float16))
        labels += [list(classes).index(row["cls"])] * len(boxes)
    if not crops:
        raise ModelError(f"{manifest} lists no readable {split} crops of {list(classes)}")
    return np.concatenate(crops), np.array(labels, np.int64), {"real_photo": len(labels)}


def build_net(n_classes: int):
    import torch.nn as nn

    def block(cin: int, cout: int) -> list:
        return [nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)]

    return nn.Sequential(*block(3, 24), *block(24, 24), nn.MaxPool2d(2), *block(24, 48), *block(48, 48),
                         nn.MaxPool2d(2), *block(48, 96), *block(96, 96), nn.MaxPool2d(2), *block(96, 128),
                         nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Dropout(0.2), nn.Linear(128, n_classes))


def rotate_hue(x, angle):
    """(B, 3, S, S) RGB in [0, 1] with each image's colours turned by ``angle`` (B,) radians about the grey axis."""
    import torch

    u = torch.full((3,), 3 ** -0.5)
    cross = torch.tensor([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    cos, sin = torch.cos(angle)[:, None, None], torch.sin(angle)[:, None, None]
    m = cos * torch.eye(3) + (1 - cos) * torch.outer(u, u) + sin * cross  # Rodrigues: (B, 3, 3)
    return torch.einsum("bij,bjhw->bihw", m, x).clamp(0, 1)


def augment(x, generator, colour: float = 0.3, recolour=None):
    """Batch augmentation on (B, 3, S, S) tensors in [0, 1] (see the module docstring); ``recolour`` (B,) marks
    the crops whose hue may be turned at random (backgrounds: a green window is as much background as a blue one)."""
    import torch
    import torch.nn.functional as F

    b, _, s, _ = x.shape
    if recolour is not None and recolour.any():
        x[recolour] = rotate_hue(x[recolour], torch.rand(int(recolour.sum()), generator=generator) * 2 * math.pi)
    small = torch.rand(b, generator=generator) < 0.5
    if small.any():  # a sign of 10-30 px upscaled to the crop size, as the detector's small boxes are
        side = int(torch.randint(10, 30, (1,), generator=generator))
        x[small] = F.interpolate(F.interpolate(x[small], size=side, mode="area"), size=s, mode="bilinear",
                                 align_corners=False)
    blur = torch.rand(b, generator=generator) < 0.2
    if blur.any():
        x[blur] = F.avg_pool2d(x[blur], 3, stride=1, padding=1, count_include_pad=False)
    angle = (torch.rand(b, generator=generator) - 0.5) * math.radians(20)
    cos, sin = torch.cos(angle), torch.sin(angle)
    theta = torch.stack([torch.stack([cos, -sin, torch.zeros(b)], 1), torch.stack([sin, cos, torch.zeros(b)], 1)], 1)
    x = F.grid_sample(x, F.affine_grid(theta, list(x.shape), align_corners=False), padding_mode="border",
                      align_corners=False)
    gain = 1 + (torch.rand(b, 3, 1, 1, generator=generator) - 0.5) * colour
    bright = 1 + (torch.rand(b, 1, 1, 1, generator=generator) - 0.5) * 0.6
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    contrast = 1 + (torch.rand(b, 1, 1, 1, generator=generator) - 0.5) * 0.6
    x = ((x - mean) * contrast + mean) * gain * bright
    return (x + torch.randn(x.shape, generator=generator) * 0.02).clamp(0, 1)


def train(x: np.ndarray, y: np.ndarray, n_classes: int, seed: int, epochs: int, threads: int, colour: float,
          log=print, background_hue: float = 0.0):
    import torch

    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    generator = torch.Generator().manual_seed(seed)
    net = build_net(n_classes)
    opt = torch.optim.AdamW(net.parameters(), lr=RECIPE["lr"], weight_decay=RECIPE["weight_decay"])
    steps = epochs * math.ceil(len(x) / RECIPE["batch"])
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=RECIPE["lr"], total_steps=steps, pct_start=0.15)
    # classes are unbalanced (background dominates): weight the loss by inverse frequency
    freq = np.bincount(y, minlength=n_classes).astype(np.float64)
    weights = torch.tensor((freq.sum() / np.maximum(freq, 1) / n_classes) ** 0.5, dtype=torch.float32)
    loss_fn = torch.nn.CrossEntropyLoss(weight=weights, label_smoothing=0.05)
    xt, yt = torch.from_numpy(x), torch.from_numpy(y)
    for epoch in range(epochs):
        net.train()
        order = torch.randperm(len(xt), generator=generator)
        total, correct, t0 = 0.0, 0, time.time()
        for i in range(0, len(order), RECIPE["batch"]):
            idx = order[i:i + RECIPE["batch"]]
            recolour = None
            if background_hue > 0:  # the background class is the last
                recolour = (yt[idx] == n_classes - 1) & (torch.rand(len(idx), generator=generator) < background_hue)
            xb = augment(xt[idx].float(), generator, colour, recolour)
            out = net(xb)
            loss = loss_fn(out, yt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
            correct += int((out.argmax(1) == yt[idx]).sum())
        log(f"epoch {epoch + 1}/{epochs}: loss {total / len(xt):.4f}, train accuracy {correct / len(xt):.4f} "
            f"({time.time() - t0:.0f} s)")
    return net.eval()


def predict(net, x: np.ndarray) -> np.ndarray:
    import torch

    with torch.no_grad():
        return np.concatenate([net(torch.from_numpy(x[i:i + 512]).float()).argmax(1).numpy()
                               for i in range(0, len(x), 512)]) if len(x) else np.zeros(0, np.int64)


def confusion(y_true: np.ndarray, y_pred: np.ndarray, classes: Sequence[str]) -> dict:
    m = np.zeros((len(classes), len(classes)), np.int64)
    np.add.at(m, (y_true, y_pred), 1)
    per_class = {c: {"n": int(m[i].sum()), "recall": round(float(m[i, i] / m[i].sum()), 4) if m[i].sum() else None}
                 for i, c in enumerate(classes)}
    return {"accuracy": round(float(np.trace(m) / max(1, m.sum())), 4), "per_class": per_class,
            "matrix": {"rows_true_cols_pred": list(classes), "counts": m.tolist()}}


def export(net, out: Path, classes: Sequence[str], family: str, crop_size: int = CROP_SIZE,
           context: float = CONTEXT) -> None:
    """The network with a softmax as ONNX; the metadata tells the pipeline how to cut its crops."""
    import onnx
    import torch

    out.parent.mkdir(parents=True, exist_ok=True)
    model = torch.nn.Sequential(net, torch.nn.Softmax(dim=1)).eval()
    dummy = torch.zeros(1, 3, crop_size, crop_size)
    torch.onnx.export(model, (dummy,), str(out), input_names=["crops"], output_names=["probs"], opset_version=17,
                      dynamic_axes={"crops": {0: "n"}, "probs": {0: "n"}}, dynamo=False)
    proto = onnx.load(str(out))
    for key, value in {"names": repr(list(classes)), "imgsz": str(crop_size), "context": str(context),
                       "description": f"tls-assist {family} crop classifier (tls-assist train-classifier)"}.items():
        proto.metadata_props.add(key=key, value=value)
    onnx.save(proto, str(out))


#: Extra held-out splits of a dataset reported per family when present (``val_sets.build_val_variant``).
HELD_OUT_VARIANTS: dict[str, tuple[str, ...]] = {"lights": ("val_tl_real",)}

#: Colour (per-channel gain) augmentation per family: none for lights, whose state is their hue.
COLOUR_AUGMENT = {"signs": 0.3, "lights": 0.0}


def build_parser() -> argparse.ArgumentParser:
    from tls_assist.config import INT8_MODEL

    ap = argparse.ArgumentParser(prog="tls-assist train-classifier", description=__doc__.split("\n\n")[0])
    ap.add_argument("--family", choices=sorted(FAMILIES), default="signs", help="which classifier (default signs)")
    ap.add_argument("--dataset", type=Path, required=True, help="a dataset written by the builder (images/, labels/)")
    ap.add_argument("--detector", type=Path, default=INT8_MODEL,
                    help="detector whose false alarms become hard negatives (default: the shipped int8 build)")
    ap.add_argument("--out", type=Path, default=None,
                    help="ONNX file (default: <sign|light>_classifier.onnx beside the dataset, in its run directory; "
                         "a candidate replaces the shipped one only when copied into tls_assist/models/)")
    ap.add_argument("--real-crops", choices=("tl_crops", "none"), default="tl_crops",
                    help="lights only: add the real photos of the tl_crops pack (its train split; its test split "
                         "is reported as val_real)")
    ap.add_argument("--data-root", type=Path, default=None,
                    help="the data packs (default: $TLS_ASSIST_DATA or shared/data beside the checkout)")
    ap.add_argument("--random-backgrounds", type=int, default=RECIPE["random_backgrounds_per_image"],
                    help="background boxes of 10-80 px at random places away from any object per training image "
                         f"(default {RECIPE['random_backgrounds_per_image']})")
    ap.add_argument("--colour-spots", type=int, default=RECIPE["colour_spots_per_image"],
                    help="lights only: background boxes around lamp-coloured spots per training image "
                         f"(default {RECIPE['colour_spots_per_image']})")
    ap.add_argument("--windows", type=int, default=RECIPE["windows_per_image"],
                    help="lights only: painted windows (framed bright panes of any hue) per training image, as "
                         f"background (default {RECIPE['windows_per_image']})")
    ap.add_argument("--background-hue", type=float, default=RECIPE["background_hue_rotation"],
                    help="lights only: share of background crops whose hue is turned at random in training "
                         f"(default {RECIPE['background_hue_rotation']})")
    ap.add_argument("--other-family-proposals", type=int, default=RECIPE["other_family_proposals"],
                    help="background crops per detector proposal of the family on an object of the other family "
                         "only, e.g. a sign proposed on a traffic light's lamp (the first as proposed, the rest "
                         f"jittered; default {RECIPE['other_family_proposals']} = such proposals are left out)")
    ap.add_argument("--other-family-parts", type=int, default=RECIPE["other_family_parts"],
                    help="background crops per labelled object of the other family, each of a random part of it "
                         "(a lamp of a head, a piece of a sign's rim; sides 0.3-0.8 of the object's; default "
                         f"{RECIPE['other_family_parts']} = none)")
    ap.add_argument("--other-family-poles", type=int, default=RECIPE["other_family_poles"],
                    help="lights only: background crops per labelled sign of the sign and its pole boxed as a head "
                         f"(default {RECIPE['other_family_poles']} = none)")
    ap.add_argument("--crop-size", type=int, default=RECIPE["crop_size"],
                    help=f"side of the network's square input in px (default {RECIPE['crop_size']})")
    ap.add_argument("--context", type=float, default=RECIPE["context"],
                    help="each crop's side as a multiple of its box's longer side: how much of what surrounds the "
                         f"object the classifier sees (default {RECIPE['context']})")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=RECIPE["epochs"])
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--report", type=Path, default=None, help="recipe and held-out accuracy as JSON "
                                                               "(default: <out stem>.json beside the model)")
    return ap


def default_out(dataset: Path, family: str) -> Path:
    """Where a classifier is written without ``--out``: beside its dataset (``runs/X/dataset`` ->
    ``runs/X/light_classifier.onnx``), never over the shipped one."""
    return dataset.parent / f"{family[:-1]}_classifier.onnx"


def report_path(a: argparse.Namespace, out: Path) -> Path:
    return a.report or out.with_suffix(".json")


def check_arguments(a: argparse.Namespace, out: Path) -> None:
    """The command line's mistakes, before any crop is cut: numbers out of range, an output that is an input (the
    detector, the dataset's own files) or the other output."""
    from tls_assist.cli.outputs import refuse_overwriting
    from tls_assist.errors import ConfigError, InputError

    for option, value, least in (("--epochs", a.epochs, 1), ("--seed", a.seed, 0), ("--threads", a.threads, 1),
                                 ("--random-backgrounds", a.random_backgrounds, 0),
                                 ("--colour-spots", a.colour_spots, 0), ("--windows", a.windows, 0),
                                 ("--other-family-proposals", a.other_family_proposals, 0),
                                 ("--other-family-parts", a.other_family_parts, 0),
                                 ("--other-family-poles", a.other_family_poles, 0),
                                 ("--crop-size", a.crop_size, MIN_CROP_SIZE)):
        if value < least:
            raise ConfigError(f"{option} {value}: expected a whole number >= {least}")
    if not 0.0 <= a.background_hue <= 1.0:  # also refuses nan
        raise ConfigError(f"--background-hue {a.background_hue}: expected a share between 0 and 1")
    if not 1.0 <= a.context <= MAX_CONTEXT:  # also refuses nan
        raise ConfigError(f"--context {a.context}: expected a multiple of the box's side from 1 to {MAX_CONTEXT}")
    report = report_path(a, out)
    inputs = [("the detector", a.detector)] if a.detector else []
    inputs += [(f"the dataset's {name}", a.dataset / name) for name in ("stats.json", "data.yaml", "data_full.yaml")]
    refuse_overwriting({"--out": out, "--report": report}, inputs)
    refuse_overwriting({"--report": report}, [("the model --out writes", out)])
    for option, path in (("--out", out), ("--report", report)):
        if path.is_dir():
            raise InputError(f"{option} {path} is a folder; give a file name")
    if a.family == "lights" and a.real_crops != "none":
        from tls_assist.training.dataset import default_data_root

        manifest = Path(a.data_root or default_data_root()) / "tl_crops" / "manifest.csv"
        if not manifest.is_file():  # read only after every crop is cut: say so now
            raise ModelError(f"no {manifest}: point --data-root at the data packs or pass --real-crops none")


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(list(argv) if argv is not None else None)
    from tls_assist.detection.onnx_detector import OnnxDetector

    classes = FAMILIES[a.family]
    out = a.out or default_out(a.dataset, a.family)
    check_arguments(a, out)
    for split in ("train", "val"):
        if not (a.dataset / "images" / split).is_dir():
            raise ModelError(f"{a.dataset} has no images/{split}; pass a dataset written by `tls-assist train`")
    family = [c for c in classes if c != BACKGROUND]
    detector = OnnxDetector(a.detector, {c: RECIPE["hard_negative_conf"] for c in family}, imgsz=640,
                            threads=a.threads) if a.detector else None
    rng = np.random.default_rng(a.seed)
    t0 = time.time()

    spots = a.colour_spots if a.family == "lights" else 0
    windows = a.windows if a.family == "lights" else 0
    background_hue = a.background_hue if a.family == "lights" else 0.0

    def crops_of(split: str):
        train = split == "train"
        return collect_crops(a.dataset / "images" / split, a.dataset / "labels" / split, classes, detector, rng,
                             POSITIVE_COPIES if train else 1, JITTER if train else 0.0, spots if train else 0,
                             windows if train else 0,
                             a.random_backgrounds if train else RECIPE["random_backgrounds_per_image"],
                             a.other_family_proposals if train else min(1, a.other_family_proposals),
                             a.other_family_parts if train else min(1, a.other_family_parts),
                             a.other_family_poles if train else min(1, a.other_family_poles), a.crop_size, a.context)

    data = {s: crops_of(s) for s in ("train", "val")}
    real = a.family == "lights" and a.real_crops != "none"
    if real:
        from tls_assist.training.dataset import default_data_root

        root = a.data_root or Path(default_data_root())
        x, y, c = real_light_crops(root, "train", classes, rng, REAL_COPIES, JITTER, a.crop_size, a.context)
        data["train"] = (np.concatenate([data["train"][0], x]), np.concatenate([data["train"][1], y]),
                         {**data["train"][2], **c})
        data["val_real"] = real_light_crops(root, "test", classes, rng, 1, 0.0, a.crop_size, a.context)
    # held-out frames with pasted real objects, where the builder wrote them (drawn last: the rest is unchanged)
    data.update({s: crops_of(s) for s in HELD_OUT_VARIANTS.get(a.family, ()) if (a.dataset / "images" / s).is_dir()})
    print("crops: " + ", ".join(f"{s} {len(d[1])} {d[2]}" for s, d in data.items())
          + f" ({time.time() - t0:.0f} s)", flush=True)
    net = train(data["train"][0], data["train"][1], len(classes), a.seed, a.epochs, a.threads,
                COLOUR_AUGMENT[a.family], log=lambda m: print(m, flush=True), background_hue=background_hue)
    report = {"recipe": {**RECIPE, "crop_size": a.crop_size, "context": a.context, "family": a.family,
                         "epochs": a.epochs, "colour_spots_per_image": spots, "windows_per_image": windows,
                         "random_backgrounds_per_image": a.random_backgrounds,
                         "other_family_proposals": a.other_family_proposals,
                         "other_family_parts": a.other_family_parts, "other_family_poles": a.other_family_poles,
                         "background_hue_rotation": background_hue, "seed": a.seed, "classes": list(classes),
                         "colour_augment": COLOUR_AUGMENT[a.family], "dataset": str(a.dataset),
                         "detector": str(a.detector), "real_crops": a.real_crops if real else "none",
                         **({"real_copies": REAL_COPIES} if real else {})},
              "crops": {s: {"n": int(len(d[1])), **d[2]} for s, d in data.items()},
              **{s: confusion(d[1], predict(net, d[0]), classes) for s, d in data.items() if s != "train"},
              "train_seconds": round(time.time() - t0)}
    export(net, out, classes, a.family, a.crop_size, a.context)
    written = report_path(a, out)
    written.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps({s: report[s] for s in data if s != "train"}, indent=1))
    print(f"wrote {out} and {written}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
