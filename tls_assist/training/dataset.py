"""Deterministic builder of the fused 9-class YOLO dataset (lights from CARLA frames, signs from composites).

Layout written under ``out_dir`` (standard Ultralytics YOLO dataset)::

    images/train/*.jpg   labels/train/*.txt    320x320 tiles (native scale, 1.5-2x upscaled, optionally shrunk), Town01/03/04
    images/val_tiles/    labels/val_tiles/     320x320 tiles from Town02 (validation during training)
    images/val/          labels/val/           full 640x380 Town02 frames (final held-out evaluation)
    data.yaml            train + val_tiles (class names quoted: ``off`` unquoted is a YAML boolean)
    data_full.yaml       train + val (full frames)
    stats.json           counts per split / class / light state / ignored boxes

Rules
* Validation = every CARLA Town02 frame (never used for training); GTSRB signs of held-out *tracks*
  (first 5 digits of the file name; ~20 % of the tracks of each class) are pasted only into validation frames.
  Icons are used in both (there is only one icon per class; speed_90 comes only from its icon).
* CARLA ``traffic_light`` boxes get a state from :mod:`tls_assist.training.lamp_state`; boxes without a
  readable lit lamp are *masked out* of the image (neither positive nor negative). CARLA's own generic
  ``traffic_sign`` boxes carry no type, so they are masked as well, except (``carla_sign_types``) in the
  training towns those typed by eye (:mod:`carla_signs`); ``carla_sign_paste_p`` pastes those too. The held-out
  town's typed signs make a set of their own (``data_val_carla_signs.yaml``). Vehicles etc. stay as background.
* Frames without lights or signs are kept as negatives.
* Optionally (``real_lights_per_frame``) real traffic-light heads (``tl_crops``, the package's train split) are
  pasted above the road of training composites; the package's test split goes into the held-out
  ``data_val_tl_real.yaml`` only. Their draws come from a generator of their own, so a build without them
  draws exactly as before (with them, the tiles may centre on a pasted head, and later draws move).
* Optionally (``distractors_per_frame``) unlabelled look-alikes of a head are pasted the same way, and
  (``windows_per_frame``) unlabelled windows are painted anywhere in the frame
  (:mod:`tls_assist.training.negatives`), each from a generator of its own: a build without them draws as before.
* Optionally (``yellow_relight_p``) CARLA red and green heads of training composites are relit as amber
  (:mod:`tls_assist.training.relight`; the training towns hold 8 readable yellow heads), from a generator of
  its own as well.

Everything is seeded; the same seed and inputs give byte-identical label files. Pure numpy / OpenCV / yaml.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from tls_assist.config import param, parameter_table
from tls_assist.training import (carla_lights, carla_signs, compose, corruptions, lamp_state, negatives, panorama,
                                 relight)
from tls_assist.training.dataset_checks import check_config, check_data_root, check_output_dir
from tls_assist.types import ALL_CLASSES, LIGHT_STATES

CLASS_ID = {c: i for i, c in enumerate(ALL_CLASSES)}
CARLA_TRAFFIC_LIGHT = 3
CARLA_TRAFFIC_SIGN = 4
VAL_TOWNS = ("Town02",)
#: Offset of the seed of the real-light generator (its own, so that the other draws do not move).
REAL_LIGHT_SEED_OFFSET = 2000
DISTRACTOR_SEED_OFFSET = 3000
WINDOW_SEED_OFFSET = 4000
RELIGHT_SEED_OFFSET = 5000
PANORAMA_SEED_OFFSET = 6000
LOW_RES_SEED_OFFSET = 7000
EXPOSURE_SEED_OFFSET = 8000
CORRUPTION_SEED_OFFSET = 9000


DEVELOPER_DATA = Path("/work/shared/data")  # where the developer machines keep the data packs


def default_data_root() -> str:
    """``$TLS_ASSIST_DATA`` if set, else ``shared/data`` beside the checkout, else the developer machines' copy."""
    if os.environ.get("TLS_ASSIST_DATA"):
        return os.environ["TLS_ASSIST_DATA"]
    beside = Path(__file__).resolve().parents[3] / "shared" / "data"
    return str(beside if beside.is_dir() else DEVELOPER_DATA)


#: What the fields added after the first model leave as they were: each defaults to its old draws, so a build
#: without it is byte-identical to one made before it existed.
_OLD_DRAWS = "0 keeps the draws of a build without it"


@dataclass
class DatasetConfig:
    """The builder's settings (``--set KEY=VALUE``; ``tls-assist train --dataset-set``): each declared once with
    its default and meaning, and the training README's settings table generated from them."""
    data_root: str = field(default_factory=default_data_root, metadata={
        "meaning": "folder holding the data packs (carla_od, icons, gtsrb_crops, tl_crops)",
        "shown": "$TLS_ASSIST_DATA, else shared/data beside the repository"})
    seed: int = param(0, "draws the composites (the held-out GTSRB tracks are split_seed's)")
    tile: int = param(320, "side of a training tile in pixels")
    variants_per_frame: int = param(2, "composites per training frame")
    tiles_per_variant: int = param(1, "object-centred tiles per composite")
    upscale_p: float = param(0.5, "share of object tiles cut from a smaller window and enlarged by a factor from "
                                  "upscale_range")
    upscale_range: tuple = param((1.5, 2.0), "enlargement of an upscaled tile, low and high")
    downscale_p: float = param(0.0, "share of object tiles cut from a larger window and shrunk by a factor from "
                                    "downscale_range, the centre object kept at downscale_min_px or more: Town01's "
                                    f"near heads of 100+ px seen at the 15-50 px they have farther away; {_OLD_DRAWS}")
    downscale_range: tuple = param((0.35, 0.7), "shrinking of a downscaled tile, low and high")
    downscale_min_px: float = param(15.0, "a shrunk tile keeps its centre object at least this tall (pixels)")
    negative_tiles: int = param(200, "random tiles (any content) from training frames, extra")
    light_centre_p: float = param(0.6, "an object tile centres on a light (if the frame has one) with this chance")
    rare_state_variants: dict = param({"yellow": 6, "green": 3}, "extra composites of a frame holding a light of "
                                                                  "this state (oversampling the rare states)")
    rare_state_centre: bool = param(False, "the extra composites of an oversampled frame centre their tile on a "
                                           "light of the rare state, not on the frame's many reds; false keeps the "
                                           "draws of a build without it")
    val_tiles_per_frame: int = param(1, "object-centred tiles per held-out frame (the val_tiles split)")
    signs_per_frame: tuple = param((0, 1, 1, 2, 2, 3), "signs pasted per composite (icons and GTSRB crops), drawn "
                                                        "uniformly")
    real_lights_per_frame: tuple = param((), "real traffic-light heads of tl_crops' train split, 10-90 px, pasted "
                                             "above the horizon of each training composite, drawn uniformly (e.g. "
                                             "[0,1,1,2]; CARLA renders one style of head, photographs show many); "
                                             "[] = none, a generator of its own")
    distractors_per_frame: tuple = param((), "unlabelled look-alikes of a head pasted per training composite, "
                                             "drawn uniformly: a head-shaped patch of the frame around a "
                                             "lamp-coloured spot that is no labelled light, hue turned at random "
                                             "(negatives.paste_distractors); [] = none, a generator of its own")
    windows_per_frame: tuple = param((), "unlabelled windows painted per training composite, drawn uniformly: a "
                                         "frame around bright panes of one random hue (negatives.paint_windows); "
                                         "[] = none, a generator of its own")
    yellow_relight_p: float = param(0.0, "chance that a CARLA red or green head of >= 10 px in a training "
                                         "composite is relit as amber (relight: its lit lamp's band swapped with "
                                         "the dark middle lamp's, hue turned), kept only if the lamp rule reads "
                                         "it yellow; the training towns hold 8 readable yellows against 487 red "
                                         f"and green heads; {_OLD_DRAWS}")
    carla_sign_types: bool = param(False, "CARLA's own signs of the training towns typed by eye "
                                          "(carla_sign_types.json) become positives instead of being masked; the "
                                          "rest stay masked")
    carla_sign_paste_p: float = param(0.0, "share of the pasted speed-limit signs cut from those CARLA signs, with "
                                           "a border of their own scene, at most twice their height, instead of an "
                                           "icon or a GTSRB crop (without them the detector finds 6 of the held-out "
                                           "town's 13 typed CARLA signs); 0 = none")
    unboxed_heads: int = param(0, "the heads the pack does not box that search rounds 1 to N found by eye "
                                  "(carla_light_gaps.json; 1: the frames as they are, 2: also enlarged 1.6x), "
                                  "added to its boxes in every town, the held-out one too: a state from the lamp "
                                  "rule where a lamp reads, masked otherwise; a later round leaves the builds of "
                                  "the earlier ones as they were; 0 keeps the labels (and draws) of a build "
                                  "without them")
    panorama_p: float = param(0.0, "share of training composites seen as the LMDrive rig's stitched panorama "
                                   "before their tiles are cut (panorama: objects 1.6x their size, re-sampled, the "
                                   "frame's content amid padding), as the pipeline sees the agent's cameras; their "
                                   f"tiles are never enlarged further; {_OLD_DRAWS}")
    low_res_p: float = param(0.0, "share of training tiles shrunk by a factor from low_res_range (area "
                                  "averaging) and enlarged back bilinearly, as the pipeline enlarges a camera image "
                                  "smaller than detection.min_imgsz: a head 2.5-4 px wide then shows as a blur a "
                                  f"pixel or two wider than its box; {_OLD_DRAWS}")
    low_res_range: tuple = param((0.4, 0.75), "shrinking of a low-resolution tile, low and high")
    sign_exposure_p: float = param(0.0, "share of the icons and GTSRB crops pasted into training composites "
                                        "darkened to the frame's light (compose.expose_to_scene): their white at a "
                                        "ratio from sign_exposure_ratio times the median luminance around them, as "
                                        "CARLA renders its own signs (the training towns' typed signs at 1.1-2.9x, "
                                        f"an icon pasted as it is 3.8x, a GTSRB photo 3.0x); {_OLD_DRAWS}")
    sign_exposure_ratio: tuple = param(compose.SCENE_EXPOSURE_RATIO, "white of an exposed sign over the median "
                                                                     "luminance around it, low and high")
    camera_corruption_p: float = param(0.0, "share of training tiles under one camera corruption (corruptions: a "
                                            "kind of camera_corruption_kinds at a severity of 1-3, drawn "
                                            "uniformly), as a real camera shows the scene; the kinds left out of "
                                            "the default (defocus, underexposure) stay unseen, so their held-out "
                                            f"sets still measure generalisation; {_OLD_DRAWS}")
    camera_corruption_kinds: tuple = param(("noise", "jpeg", "motion_blur", "haze", "colour_cast"),
                                           "the corruptions camera_corruption_p draws from")
    gtsrb_val_fraction: float = param(0.2, "share of the GTSRB tracks (first 5 digits of the file name) held out "
                                           "for the held-out sets, whole tracks")
    split_seed: int = param(0, "draws the held-out GTSRB tracks, apart from seed: datasets built with other seeds "
                               "hold out the same tracks, so a model trained on one is never evaluated on tracks "
                               "it trained on in another's held-out sets")
    min_visible: float = param(0.5, "a box cut by a tile edge is kept if at least this share is inside, else "
                                    "masked")
    min_box_px: float = param(3.0, "a box left shorter than this in a tile (pixels) is masked, not labelled")
    jpeg_quality: int = param(92, "JPEG quality of the written images")

    def __post_init__(self) -> None:
        check_config(self)

    def to_json(self) -> dict:
        return asdict(self)


def settings_table() -> str:
    """Every :class:`DatasetConfig` field, its default and its meaning, as a Markdown table."""
    return parameter_table(DatasetConfig())


def gtsrb_tracks(cfg: DatasetConfig) -> dict[str, set]:
    """The GTSRB tracks of training (``"train"``) and of the held-out sets (``"val"``), as ``(class, track)``."""
    rows = compose.read_gtsrb_labels(Path(cfg.data_root) / "gtsrb_crops")
    return compose.split_gtsrb_tracks(rows, cfg.gtsrb_val_fraction, cfg.split_seed)


def dataset_config(seed: int, preset: dict | None = None, settings: Sequence[str] = (),
                   data_root: str | None = None) -> DatasetConfig:
    """A :class:`DatasetConfig` from a preset's ``dataset`` dict and ``KEY=VALUE`` settings (values read as
    YAML; lists become tuples). An unknown key or unreadable value raises ``ValueError`` naming it."""
    import dataclasses

    from tls_assist.training.settings import parse_settings

    fields = {f.name for f in dataclasses.fields(DatasetConfig)} - {"seed", "data_root"}
    values = {**(preset or {}), **parse_settings(settings, fields, "dataset")}
    return DatasetConfig(seed=seed, **values, **({"data_root": data_root} if data_root else {}))


@dataclass
class Frame:
    stem: str
    town: str
    image: np.ndarray  # BGR, ignored objects masked
    boxes: list = field(default_factory=list)  # [(cls_name, (x1, y1, x2, y2))]


def read_yolo_labels(path: Path) -> list[tuple[int, list[float]]]:
    rows = []
    if path.exists():
        for line in path.read_text().splitlines():
            parts = line.split()
            if len(parts) == 5:
                rows.append((int(parts[0]), [float(v) for v in parts[1:]]))
    return rows


def carla_boxes(image_bgr: np.ndarray, label_path: Path, unboxed_heads: int = 0
                ) -> list[tuple[int, int, tuple[int, int, int, int], str | None]]:
    """The traffic-light and traffic-sign boxes of one CARLA frame: (label line, CARLA class, integer pixel box,
    lamp state; None for signs and for lights without a readable lit lamp). Empty boxes are left out. With
    ``unboxed_heads`` = N the heads the pack does not box that search rounds 1 to N found (:mod:`carla_lights`)
    follow, numbered on from the label lines, an uncertain one without a state. The one reading of the labels
    that the dataset and the label sheets share."""
    H, W = image_bgr.shape[:2]
    rows = read_yolo_labels(label_path)
    found = []  # (label line, CARLA class, box, whether its lamp is to be read)
    for index, (cls, row) in enumerate(rows):
        if cls not in (CARLA_TRAFFIC_LIGHT, CARLA_TRAFFIC_SIGN):
            continue
        b = lamp_state.yolo_to_xyxy(row, W, H)
        if b[2] > b[0] and b[3] > b[1]:
            found.append((index, cls, b, cls == CARLA_TRAFFIC_LIGHT))
    if unboxed_heads:
        added = carla_lights.unboxed_heads(unboxed_heads).get(label_path.stem, ())
        found += [(len(rows) + k, CARLA_TRAFFIC_LIGHT, b, certain) for k, (b, certain) in enumerate(added)]
    return [(index, cls, b, lamp_state.classify_box(image_bgr, b).state if read else None)
            for index, cls, b, read in found]


def load_carla_frame(images_dir: Path, labels_dir: Path, stem: str, stats: Counter | None = None,
                     sign_types: dict[tuple[str, int], str] | None = None, unboxed_heads: int = 0) -> Frame:
    """Read one CARLA frame, derive light states, mask ignored lights and the signs ``sign_types`` (see
    :mod:`carla_signs`) does not type (all of them without it); ``unboxed_heads``: see :func:`carla_boxes`."""
    im = cv2.imread(str(images_dir / f"{stem}.jpg"), cv2.IMREAD_COLOR)
    if im is None:
        raise FileNotFoundError(images_dir / f"{stem}.jpg")
    boxes, ignore = [], []
    for index, cls, b, st in carla_boxes(im, labels_dir / f"{stem}.txt", unboxed_heads):
        if cls == CARLA_TRAFFIC_SIGN:
            sign = (sign_types or {}).get((stem, index))
            if sign is None:
                ignore.append(b)
            else:
                boxes.append((sign, tuple(float(v) for v in b)))
            if stats is not None:
                stats["carla_sign_masked" if sign is None else "carla_sign_typed"] += 1
            continue
        if stats is not None:
            stats[f"light_{st}"] += 1
        if st is None:
            ignore.append(b)
        else:
            boxes.append((st, tuple(float(v) for v in b)))
    img = lamp_state.mask_boxes(im, ignore) if ignore else im
    return Frame(stem, stem.split("_")[0], img, boxes)


def list_carla(data_root: str | Path) -> list[str]:
    return sorted(p.stem for p in (Path(data_root) / "carla_od" / "images").glob("*.jpg"))


def cut_tile(image: np.ndarray, boxes: Sequence, window: Sequence[float], tile: int, min_visible: float,
             min_box_px: float) -> tuple[np.ndarray, list]:
    """Crop ``window`` (x, y, size) from ``image``, resize to ``tile`` px, return tile and boxes in tile pixels.
    Boxes mostly cut away by the window edge are masked in the tile."""
    x0, y0, size = window
    s = tile / size
    M = np.array([[s, 0, -x0 * s], [0, s, -y0 * s]], np.float32)
    interp = cv2.INTER_LINEAR if s > 1 else cv2.INTER_AREA
    out = cv2.warpAffine(image, M, (tile, tile), flags=interp, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=(114, 114, 114))
    kept, masked = [], []
    for cls, (x1, y1, x2, y2) in boxes:
        tx1, ty1, tx2, ty2 = (x1 - x0) * s, (y1 - y0) * s, (x2 - x0) * s, (y2 - y0) * s
        cx1, cy1, cx2, cy2 = max(0, tx1), max(0, ty1), min(tile, tx2), min(tile, ty2)
        if cx2 <= cx1 or cy2 <= cy1:
            continue
        vis = (cx2 - cx1) * (cy2 - cy1) / max(1e-6, (tx2 - tx1) * (ty2 - ty1))
        if vis >= min_visible and (cy2 - cy1) >= min_box_px and (cx2 - cx1) >= 1.5:
            kept.append((cls, (cx1, cy1, cx2, cy2)))
        else:
            masked.append((int(cx1), int(cy1), int(math.ceil(cx2)), int(math.ceil(cy2))))
    if masked:
        out = lamp_state.mask_boxes(out, masked, pad=1)
    return out, kept


def low_res(tile: np.ndarray, factor: float) -> np.ndarray:
    """``tile`` as a camera image ``factor`` times its resolution shows it once enlarged back to the same size:
    shrunk with area averaging (the camera's coarser pixels), enlarged bilinearly (the pipeline's enlargement)."""
    h, w = tile.shape[:2]
    small = cv2.resize(tile, (max(1, round(w * factor)), max(1, round(h * factor))), interpolation=cv2.INTER_AREA)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def _object_window(rng: np.random.Generator, box: Sequence[float], W: int, H: int, size: float) -> tuple:
    x1, y1, x2, y2 = box
    # place the object at a random position inside the window (10-90 %), then clip the window into the frame
    fx, fy = rng.uniform(0.1, 0.9), rng.uniform(0.1, 0.9)
    ox = (x1 + x2) / 2 - fx * size
    oy = (y1 + y2) / 2 - fy * size
    ox = float(np.clip(ox, 0, max(0, W - size)))
    oy = float(np.clip(oy, 0, max(0, H - size)))
    return ox, oy, size


def _random_window(rng: np.random.Generator, W: int, H: int, size: float) -> tuple:
    return float(rng.uniform(0, max(0, W - size))), float(rng.uniform(0, max(0, H - size))), size


def yolo_lines(boxes: Sequence, w: int, h: int) -> str:
    """YOLO label lines (class id, centre, size, relative to the w x h image) of (class, pixel box) pairs."""
    lines = []
    for cls, (x1, y1, x2, y2) in boxes:
        lines.append(f"{CLASS_ID[cls]} {(x1 + x2) / 2 / w:.6f} {(y1 + y2) / 2 / h:.6f} "
                     f"{(x2 - x1) / w:.6f} {(y2 - y1) / h:.6f}")
    return "\n".join(lines) + ("\n" if lines else "")


def write_origins(path: Path, origins: Sequence[str]) -> None:
    """One origin token per label line (``carla``, ``icon``, ``gtsrb``, ``tl_real``), so that the evaluation can
    score the objects of each origin apart."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{o}\n" for o in origins))


def write_data_yaml(path: Path, val: str) -> None:
    """An Ultralytics data.yaml in the dataset's root folder. No ``path`` key: Ultralytics and ``tls-assist
    eval`` then take the yaml's own folder as the root, so a dataset moved or copied (or linked by
    ``--reuse-dataset``) still trains and evaluates; an absolute path would keep pointing at where it was built."""
    names = "\n".join(f'  {i}: "{c}"' for i, c in enumerate(ALL_CLASSES))
    path.write_text(f'train: images/train\nval: images/{val}\nnames:\n{names}\n')


def build_dataset(out_dir: str | Path, cfg: DatasetConfig | None = None, limit_frames: int | None = None) -> dict:
    """Build the dataset into ``out_dir`` (a dataset this builder wrote there is replaced; any other content, or
    the data root, is refused: :func:`check_output_dir`) and return its stats."""
    cfg = cfg or DatasetConfig()
    check_config(cfg)
    check_output_dir(out_dir, cfg.data_root)
    check_data_root(cfg)
    out = Path(out_dir).resolve()
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    for split in ("train", "val_tiles", "val"):
        (tmp / "images" / split).mkdir(parents=True)
        (tmp / "labels" / split).mkdir(parents=True)
    root = Path(cfg.data_root)
    cdir = root / "carla_od"
    rng = np.random.default_rng(cfg.seed)
    light_stats: Counter = Counter()
    light_stats_by_split = {"train": Counter(), "val": Counter()}
    box_counts = {s: Counter() for s in ("train", "val_tiles", "val")}
    img_counts = Counter()
    neg_counts = Counter()
    origin_counts = {s: Counter() for s in ("train", "val_tiles", "val")}

    tracks = gtsrb_tracks(cfg)
    icons = compose.load_icons(root / "icons")
    sources = {
        "train": icons + compose.load_gtsrb(root / "gtsrb_crops", tracks["train"]),
        "val": icons + compose.load_gtsrb(root / "gtsrb_crops", tracks["val"]),
    }
    if cfg.carla_sign_paste_p:
        train_towns = sorted({s.split("_")[0] for s in list_carla(root)} - set(VAL_TOWNS))
        sources["train"] += carla_signs.carla_sign_sources(cdir, train_towns)
    train_sign_types = carla_signs.sign_types() if cfg.carla_sign_types else None

    real_lights = compose.load_real_lights(root / "tl_crops", "train") if cfg.real_lights_per_frame else []
    light_rng = np.random.default_rng(cfg.seed + REAL_LIGHT_SEED_OFFSET)
    distractor_rng = np.random.default_rng(cfg.seed + DISTRACTOR_SEED_OFFSET)
    window_rng = np.random.default_rng(cfg.seed + WINDOW_SEED_OFFSET)
    relight_rng = np.random.default_rng(cfg.seed + RELIGHT_SEED_OFFSET)
    panorama_rng = np.random.default_rng(cfg.seed + PANORAMA_SEED_OFFSET)
    low_res_rng = np.random.default_rng(cfg.seed + LOW_RES_SEED_OFFSET)
    exposure_rng = np.random.default_rng(cfg.seed + EXPOSURE_SEED_OFFSET)
    corruption_rng = np.random.default_rng(cfg.seed + CORRUPTION_SEED_OFFSET)

    stems = list_carla(root)
    if limit_frames:
        stems = stems[:limit_frames] + [s for s in stems if s.startswith(VAL_TOWNS)][: max(1, limit_frames // 4)]
        stems = sorted(set(stems))

    def save(split: str, name: str, img: np.ndarray, boxes: Sequence, origins: Sequence[str] | None = None) -> None:
        cv2.imwrite(str(tmp / "images" / split / f"{name}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality])
        h, w = img.shape[:2]
        (tmp / "labels" / split / f"{name}.txt").write_text(yolo_lines(boxes, w, h))
        if origins is not None:
            write_origins(tmp / "origins" / split / f"{name}.txt", origins)
        img_counts[split] += 1
        if not boxes:
            neg_counts[split] += 1
        for c, _ in boxes:
            box_counts[split][c] += 1

    def pick_scale() -> float:
        r = rng.random()
        if r < cfg.upscale_p:
            return float(rng.uniform(*cfg.upscale_range))
        if r < cfg.upscale_p + cfg.downscale_p:
            return float(rng.uniform(*cfg.downscale_range))
        return 1.0

    for stem in stems:
        fstats: Counter = Counter()
        is_val = stem.split("_")[0] in VAL_TOWNS
        fr = load_carla_frame(cdir / "images", cdir / "labels", stem, fstats, None if is_val else train_sign_types,
                              cfg.unboxed_heads)
        light_stats.update(fstats)
        light_stats_by_split["val" if is_val else "train"].update(fstats)
        H, W = fr.image.shape[:2]
        avoid = [b for _, b in fr.boxes]
        if is_val:
            n = int(rng.choice(cfg.signs_per_frame))
            img, placed = compose.compose_frame(fr.image, sources["val"], rng, n, avoid)
            boxes = fr.boxes + [(p.cls, p.box) for p in placed]
            for p in placed:
                origin_counts["val"][p.origin] += 1
            save("val", stem, img, boxes, origins=["carla"] * len(fr.boxes) + [p.origin for p in placed])
            for k in range(cfg.val_tiles_per_frame):
                size = cfg.tile / pick_scale()
                win = (_object_window(rng, boxes[int(rng.integers(len(boxes)))][1], W, H, size) if boxes
                       else _random_window(rng, W, H, size))
                t, tb = cut_tile(img, boxes, win, cfg.tile, cfg.min_visible, cfg.min_box_px)
                save("val_tiles", f"{stem}_t{k}", t, tb)
            continue
        states = {c for c, _ in fr.boxes}
        n_var = max([cfg.variants_per_frame] + [cfg.rare_state_variants.get(c, 0) for c in states])
        rare_idx = [i for i, b in enumerate(fr.boxes) if cfg.rare_state_variants.get(b[0], 0) > cfg.variants_per_frame]
        for v in range(n_var):
            H, W = fr.image.shape[:2]  # a panorama composite changes them
            rare = [fr.boxes[i] for i in rare_idx]
            frame_image, frame_boxes = fr.image, fr.boxes
            if cfg.yellow_relight_p:
                frame_image, frame_boxes = relight.relight_boxes(fr.image, fr.boxes, relight_rng,
                                                                 cfg.yellow_relight_p)
                origin_counts["train"]["relit_yellow"] += sum(
                    1 for (a, _), (b, _) in zip(fr.boxes, frame_boxes) if a != b)
            n = int(rng.choice(cfg.signs_per_frame))
            img, placed = compose.compose_frame(frame_image, sources["train"], rng, n, avoid,
                                                carla_p=cfg.carla_sign_paste_p, exposure_p=cfg.sign_exposure_p,
                                                exposure_rng=exposure_rng,
                                                exposure_ratio=cfg.sign_exposure_ratio)
            if real_lights:
                n_lights = int(light_rng.choice(cfg.real_lights_per_frame))
                img, heads = compose.compose_frame(img, real_lights, light_rng, n_lights,
                                                   avoid + [p.box for p in placed], lights=True)
                placed = placed + heads
            boxes = frame_boxes + [(p.cls, p.box) for p in placed]
            if cfg.distractors_per_frame:
                img, fakes = negatives.paste_distractors(
                    img, distractor_rng, int(distractor_rng.choice(cfg.distractors_per_frame)),
                    [b for c, b in boxes if c in LIGHT_STATES], [b for _, b in boxes])
                origin_counts["train"]["distractor"] += len(fakes)
            if cfg.windows_per_frame:
                img, windows = negatives.paint_windows(img, avoid + [b for _, b in boxes], window_rng,
                                                       int(window_rng.choice(cfg.windows_per_frame)))
                origin_counts["train"]["window"] += len(windows)
            for p in placed:
                origin_counts["train"][p.origin] += 1
                if p.exposed:
                    origin_counts["train"]["exposed_to_scene"] += 1
            seen_as_panorama = bool(cfg.panorama_p) and panorama_rng.random() < cfg.panorama_p
            if seen_as_panorama:
                img, carried, kept = panorama.as_panorama(img, [b for _, b in boxes])
                moved = dict(zip(kept, carried))
                rare = [(fr.boxes[i][0], moved[i]) for i in rare_idx if i in moved]
                frame_boxes = [(frame_boxes[i][0], moved[i]) for i in range(len(frame_boxes)) if i in moved]
                boxes = [(boxes[i][0], b) for i, b in zip(kept, carried)]
                H, W = img.shape[:2]
                origin_counts["train"]["panorama"] += 1
            for k in range(cfg.tiles_per_variant):
                scale = pick_scale()
                if seen_as_panorama:
                    scale = min(scale, 1.0)  # its objects are 1.6x already
                pool = frame_boxes if (frame_boxes and rng.random() < cfg.light_centre_p) else boxes
                if cfg.rare_state_centre and rare and v >= cfg.variants_per_frame:
                    pool = rare
                if pool:
                    centre = pool[int(rng.integers(len(pool)))][1]
                    if scale < 1.0:
                        scale = min(1.0, max(scale, cfg.downscale_min_px / max(centre[3] - centre[1], 1.0)))
                    win = _object_window(rng, centre, W, H, cfg.tile / scale)
                else:
                    win = _random_window(rng, W, H, cfg.tile / scale)
                t, tb = cut_tile(img, boxes, win, cfg.tile, cfg.min_visible, cfg.min_box_px)
                if cfg.low_res_p and low_res_rng.random() < cfg.low_res_p:
                    t = low_res(t, float(low_res_rng.uniform(*cfg.low_res_range)))
                    origin_counts["train"]["low_res"] += 1
                if cfg.camera_corruption_p and corruption_rng.random() < cfg.camera_corruption_p:
                    kind = str(corruption_rng.choice(cfg.camera_corruption_kinds))
                    t = corruptions.CORRUPTIONS[kind](t, int(corruption_rng.integers(1, 4)), corruption_rng)
                    origin_counts["train"]["corrupted"] += 1
                    origin_counts["train"][f"corrupted_{kind}"] += 1
                save("train", f"{stem}_v{v}_t{k}", t, tb)
    # extra random (mostly negative) tiles from training frames, native scale, no composites
    train_stems = [s for s in stems if not s.startswith(VAL_TOWNS)]
    for i in range(cfg.negative_tiles if train_stems else 0):
        stem = train_stems[int(rng.integers(len(train_stems)))]
        fr = load_carla_frame(cdir / "images", cdir / "labels", stem, sign_types=train_sign_types,
                              unboxed_heads=cfg.unboxed_heads)
        H, W = fr.image.shape[:2]
        t, tb = cut_tile(fr.image, fr.boxes, _random_window(rng, W, H, cfg.tile), cfg.tile, cfg.min_visible,
                         cfg.min_box_px)
        save("train", f"{stem}_neg{i}", t, tb)

    stats = {
        "config": cfg.to_json(),
        "images": dict(img_counts),
        "negative_images": dict(neg_counts),
        "boxes": {s: {c: box_counts[s].get(c, 0) for c in ALL_CLASSES} for s in box_counts},
        "light_states_all_frames": {k: light_stats.get(k, 0) for k in
                                    ("light_red", "light_yellow", "light_green", "light_off", "light_None")},
        "light_states_by_split": {s: dict(c) for s, c in light_stats_by_split.items()},
        "carla_signs_masked": light_stats.get("carla_sign_masked", 0),
        "carla_signs_typed": light_stats.get("carla_sign_typed", 0),
        "unboxed_heads_added": (sum(len(v) for k, v in carla_lights.unboxed_heads(cfg.unboxed_heads).items()
                                    if k in stems)
                                if cfg.unboxed_heads else 0),
        "sign_origins": {s: dict(c) for s, c in origin_counts.items() if c},
        "gtsrb_tracks": {s: len(v) for s, v in tracks.items()},
        "gtsrb_val_tracks": sorted(f"{c}/{t}" for c, t in tracks["val"]),
    }
    (tmp / "stats.json").write_text(json.dumps(stats, indent=2))
    write_data_yaml(tmp / "data.yaml", "val_tiles")
    write_data_yaml(tmp / "data_full.yaml", "val")
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)
    return stats


def main(argv: Sequence[str] | None = None) -> int:
    import argparse

    from tls_assist.training.corruptions import CORRUPTIONS, parse_corruptions
    from tls_assist.training.val_sets import VAL_SCALES, build_val_variants

    ap = argparse.ArgumentParser(prog="python -m tls_assist.training dataset",
                                 description="build the tls-assist YOLO dataset")
    ap.add_argument("out_dir", nargs="?", help="the folder to write the dataset to")
    ap.add_argument("--settings", action="store_true",
                    help="print every --set KEY with its default and meaning (the Markdown table that "
                         "tls_assist/training/README.md embeds) and exit")
    ap.add_argument("--data-root", default=None, help="the data packs (default: $TLS_ASSIST_DATA or shared/data)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a DatasetConfig field, e.g. downscale_p=0.3 (repeatable; --settings lists them)")
    ap.add_argument("--val-variants", action="store_true",
                    help="also write the extra held-out sets: signs of one origin (data_val_icon.yaml, "
                         "data_val_gtsrb.yaml), real traffic-light heads of the tl_crops test split "
                         "(data_val_tl_real.yaml), both at half size (data_val_x0.5.yaml, data_val_tl_real_x0.5.yaml) and the frames "
                         "two by two side by side (data_val_pairs.yaml, data_val_pairs_tl_real.yaml, "
                         "data_val_pairs_x0.5.yaml)")
    ap.add_argument("--val-scales", type=float, nargs="+", default=None, metavar="S",
                    help="with --val-variants: the sizes of the resized held-out sets, data_val_x<S>.yaml and "
                         "data_val_tl_real_x<S>.yaml "
                         "(default: 0.5); e.g. 0.75 shows what a detector input of 0.75 of the panorama would see")
    ap.add_argument("--val-corruptions", nargs="+", default=[], metavar="NAME[:SEVERITY]",
                    help="with --val-variants: also the held-out frames (and those with real heads) under these "
                         "camera corruptions, data_val_<NAME><SEVERITY>.yaml; severity 1-3, default 2; 'all' = "
                         f"every corruption ({', '.join(CORRUPTIONS)}); see tls_assist/training/corruptions.py")
    a = ap.parse_args(argv)
    if a.settings:
        print(settings_table(), end="")
        return 0
    if a.out_dir is None:
        ap.error("the following arguments are required: out_dir (or --settings)")
    if not a.val_variants and (a.val_scales is not None or a.val_corruptions):
        # refused before the build: the held-out sets asked for would otherwise be silently missing
        ap.error("--val-scales and --val-corruptions choose among the extra held-out sets: add --val-variants")
    a.val_scales = list(VAL_SCALES) if a.val_scales is None else a.val_scales
    if any(not 0.0 < s <= 4.0 for s in a.val_scales):
        ap.error(f"--val-scales: each size must lie in (0, 4], got {a.val_scales}")
    try:
        corrupted = [c for spec in a.val_corruptions for c in parse_corruptions(spec)]
    except ValueError as e:
        ap.error(f"--val-corruptions: {e}")
    from tls_assist.errors import ConfigError

    if a.seed < 0:
        raise ConfigError(f"--seed {a.seed}: expected a whole number >= 0")
    try:
        cfg = dataset_config(a.seed, None, a.set, a.data_root)
    except ValueError as e:
        raise ConfigError(f"--set: {e}") from None
    stats = build_dataset(a.out_dir, cfg)  # checks OUT and the data root first, before anything is deleted
    print(json.dumps({k: stats[k] for k in ("images", "boxes", "light_states_all_frames")}, indent=2))
    if a.val_variants:
        try:
            build_val_variants(a.out_dir, cfg, scales=a.val_scales, corrupted=corrupted)
        except (OSError, ValueError) as e:  # an unreadable or odd held-out frame: say which, keep the dataset
            print(f"dataset: the extra held-out sets could not be written ({e}); the dataset itself is complete",
                  file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
