"""The extra held-out sets of a built dataset (``tls-assist``'s ``--val-variants``), each an ``images/<split>``,
``labels/<split>`` (and ``origins/<split>``) folder beside ``images/val`` with its own ``data_<split>.yaml``:

* ``val_<origin>``: every Town02 frame with pasted objects of one origin only (held-out GTSRB tracks, icons, or
  the real heads of the ``tl_crops`` test split), so that each is scored apart; ``val_carla_signs``: the frames
  as they are, with nothing pasted and CARLA's own signs typed by eye as ground truth (:mod:`carla_signs`);
* ``val_x<scale>`` / ``val_tl_real_x<scale>``: the held-out frames, and those with the real heads, resized (small
  objects the full-size frames hardly hold);
* ``val_pairs`` / ``val_pairs_tl_real`` / ``val_pairs_x<scale>``: those frames two by two side by side (a panorama's width with every
  object at its own size);
* ``val_panorama`` / ``val_tl_real_panorama``: each held-out frame as the LMDrive rig's stitched panorama shows it
  (:func:`build_panorama_variant`: its three views re-projected from the frame, stitched, the boxes carried
  along), where every object appears at the front camera's focal length, about 1.6x its size in the frame.

Everything is seeded or a pure function of the built frames, like the dataset itself.
"""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from tls_assist.training import carla_signs, compose
from tls_assist.training.dataset import (VAL_TOWNS, DatasetConfig, list_carla, load_carla_frame, write_data_yaml,
                                         write_origins, yolo_lines)
from tls_assist.types import ALL_CLASSES, LIGHT_STATES

#: Sizes of the resized held-out sets :func:`build_val_variants` writes by default.
VAL_SCALES = (0.5,)


def build_val_variants(ds_dir: str | Path, cfg: DatasetConfig, only_missing: bool = False,
                       scales: Sequence[float] = VAL_SCALES) -> None:
    """The extra held-out sets :func:`build_val_variant` (one per origin of the pasted objects),
    :func:`build_scaled_variant` (one per size in ``scales``, of the frames and of those with real heads),
    :func:`build_paired_variant` (the full-size frames, the real-head set and each resized set side by side) and
    :func:`build_panorama_variant` (the full-size frames and the real-head set as the rig's panorama)."""
    ds_dir = Path(ds_dir)
    for origin in VAL_ORIGINS:
        if not (only_missing and (ds_dir / f"data_val_{origin}.yaml").exists()):
            build_val_variant(ds_dir, origin, cfg)
    for scale in scales:
        for source in ("val", "val_tl_real"):
            if not (only_missing and (ds_dir / f"data_{source}_x{scale:g}.yaml").exists()):
                build_scaled_variant(ds_dir, scale, source)
    for source in ("val", "val_tl_real", *(f"val_x{scale:g}" for scale in scales)):
        if not (only_missing and (ds_dir / f"data_{paired_name(source)}.yaml").exists()):
            build_paired_variant(ds_dir, source)
    for source in ("val", "val_tl_real"):
        if not (only_missing and (ds_dir / f"data_{source}_panorama.yaml").exists()):
            build_panorama_variant(ds_dir, source)


#: The pasted-object origins of the held-out sets :func:`build_val_variant` writes.
VAL_ORIGINS = ("gtsrb", "icon", "tl_real", "carla_signs")
#: Origin token of CARLA's own (typed) signs in the ``val_carla_signs`` set.
CARLA_SIGN_ORIGIN = "carla_sign"
#: Real heads per held-out frame of the ``tl_real`` set (the 297 test-split heads over Town02's 184 frames).
VAL_REAL_LIGHTS_PER_FRAME = (1, 1, 2, 2, 3)


def build_val_variant(ds_dir: str | Path, origin: str, cfg: DatasetConfig | None = None) -> dict:
    """Extra held-out set inside an existing dataset: all Town02 frames (their derived light labels) with
    pasted objects only from ``origin``: signs ("gtsrb" = held-out GTSRB tracks, "icon" = icons) or real
    traffic-light heads ("tl_real" = the tl_crops package's test split; no signs; an ``origins`` file per frame
    tells them from the CARLA heads, so the evaluation scores them apart); "carla_signs": nothing pasted, CARLA's
    own signs typed by eye unmasked as ground truth (origin ``carla_sign``). Written as ``images/val_<origin>``,
    ``labels/val_<origin>`` and ``data_val_<origin>.yaml``; seeded separately (seed + 1000) so the main
    dataset is unchanged."""
    cfg = cfg or DatasetConfig()
    ds_dir = Path(ds_dir)
    root = Path(cfg.data_root)
    cdir = root / "carla_od"
    split = f"val_{origin}"
    for sub in ("images", "labels", "origins"):
        d = ds_dir / sub / split
        if d.exists():
            shutil.rmtree(d)
    for sub in ("images", "labels"):
        (ds_dir / sub / split).mkdir(parents=True)
    rng = np.random.default_rng(cfg.seed + 1000)
    rows = compose.read_gtsrb_labels(root / "gtsrb_crops")
    tracks = compose.split_gtsrb_tracks(rows, cfg.gtsrb_val_fraction, cfg.seed)
    if origin == "gtsrb":
        sources = compose.load_gtsrb(root / "gtsrb_crops", tracks["val"])
    elif origin == "icon":
        sources = compose.load_icons(root / "icons")
    elif origin == "tl_real":
        sources = compose.load_real_lights(root / "tl_crops", "test")
    elif origin == "carla_signs":
        sources = []
    else:
        raise ValueError(f"unknown origin {origin!r}")
    counts: Counter = Counter()
    n_img = 0
    lights = origin == "tl_real"
    types = carla_signs.sign_types() if origin == "carla_signs" else None
    for stem in [s for s in list_carla(root) if s.startswith(VAL_TOWNS)]:
        fr = load_carla_frame(cdir / "images", cdir / "labels", stem, sign_types=types)
        placed: list = []
        img = fr.image
        if sources:
            n = int(rng.choice(VAL_REAL_LIGHTS_PER_FRAME if lights else cfg.signs_per_frame))
            img, placed = compose.compose_frame(fr.image, sources, rng, n, [b for _, b in fr.boxes], lights=lights)
        boxes = fr.boxes + [(p.cls, p.box) for p in placed]
        cv2.imwrite(str(ds_dir / "images" / split / f"{stem}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality])
        (ds_dir / "labels" / split / f"{stem}.txt").write_text(yolo_lines(boxes, img.shape[1], img.shape[0]))
        if lights:
            write_origins(ds_dir / "origins" / split / f"{stem}.txt",
                          ["carla"] * len(fr.boxes) + [p.origin for p in placed])
        elif types is not None:  # CARLA's own signs apart from its lights, so no pasted-sign target reads them
            write_origins(ds_dir / "origins" / split / f"{stem}.txt",
                          [CARLA_SIGN_ORIGIN if c not in LIGHT_STATES else "carla" for c, _ in boxes])
        n_img += 1
        counts.update(c for c, _ in boxes)
    write_data_yaml(ds_dir / f"data_{split}.yaml", ds_dir, split)
    return {"split": split, "images": n_img, "boxes": {c: counts.get(c, 0) for c in ALL_CLASSES}}


def _fresh_split_dirs(ds_dir: Path, source: str, split: str) -> None:
    """Empty ``images`` / ``labels`` / ``origins`` folders for ``split``, one for each that ``source`` has."""
    for sub in ("images", "labels", "origins"):
        if (ds_dir / sub / source).is_dir():
            d = ds_dir / sub / split
            if d.exists():
                shutil.rmtree(d)
            d.mkdir(parents=True)


def build_scaled_variant(ds_dir: str | Path, scale: float, source: str = "val") -> dict:
    """The held-out frames of ``images/<source>`` resized by ``scale`` (INTER_AREA), labels unchanged (YOLO
    labels are relative), as ``images/<source>_x<scale>`` and ``data_<source>_x<scale>.yaml`` (``val_x0.5``):
    at 0.5 the held-out town's 15-50 px lights become the 8-25 px lights a 10-15 px target needs, of which the
    full-size frames hold one."""
    ds_dir = Path(ds_dir)
    split = f"{source}_x{scale:g}"
    _fresh_split_dirs(ds_dir, source, split)
    n_img = 0
    for path in sorted((ds_dir / "images" / source).glob("*.jpg")):
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise FileNotFoundError(path)
        size = (max(1, round(img.shape[1] * scale)), max(1, round(img.shape[0] * scale)))
        cv2.imwrite(str(ds_dir / "images" / split / path.name), cv2.resize(img, size, interpolation=cv2.INTER_AREA),
                    [cv2.IMWRITE_JPEG_QUALITY, 95])
        for sub in ("labels", "origins"):
            label = ds_dir / sub / source / f"{path.stem}.txt"
            if label.is_file():
                shutil.copy(label, ds_dir / sub / split / label.name)
        n_img += 1
    write_data_yaml(ds_dir / f"data_{split}.yaml", ds_dir, split)
    return {"split": split, "images": n_img, "scale": scale}


def paired_name(source: str) -> str:
    """The split of ``source``'s frames side by side: ``val`` -> ``val_pairs``, ``val_x0.75`` -> ``val_pairs_x0.75``."""
    return source.replace("val", "val_pairs", 1)


def build_paired_variant(ds_dir: str | Path, source: str = "val") -> dict:
    """The held-out frames of ``images/<source>`` two by two side by side (file order; an odd last frame left
    out), labels and origins of both, as ``images/<paired_name(source)>`` (PNG: the frames' pixels unchanged) and
    its ``data_*.yaml``: a 1280x380 frame with every object at its own size, for what is measured on wide frames
    (a panorama's width) that a 640-wide frame does not show, e.g. ``detection.focus_imgsz``."""
    ds_dir = Path(ds_dir)
    split = paired_name(source)
    _fresh_split_dirs(ds_dir, source, split)
    frames = sorted((ds_dir / "images" / source).glob("*.jpg"))
    n_img = 0
    for left, right in zip(frames[0::2], frames[1::2]):
        images = [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in (left, right)]
        if any(img is None for img in images):
            raise FileNotFoundError(left if images[0] is None else right)
        if images[0].shape != images[1].shape:
            raise ValueError(f"{left.name} and {right.name} differ in size; cannot put them side by side")
        stem = f"{left.stem}__{right.stem}"
        cv2.imwrite(str(ds_dir / "images" / split / f"{stem}.png"), np.concatenate(images, axis=1))
        label_lines, origins = [], []
        for k, path in enumerate((left, right)):  # x and width halve, the right frame's shifted by half
            lines = _lines(ds_dir / "labels" / source / f"{path.stem}.txt")
            for line in lines:
                cls, x, y, w, h = line.split()
                label_lines.append(f"{cls} {(float(x) + k) / 2:.6f} {y} {float(w) / 2:.6f} {h}")
            tokens = _lines(ds_dir / "origins" / source / f"{path.stem}.txt")
            origins += tokens if len(tokens) == len(lines) else ["-"] * len(lines)  # "-": origin unknown
        (ds_dir / "labels" / split / f"{stem}.txt").write_text("".join(f"{line}\n" for line in label_lines))
        if (ds_dir / "origins" / source).is_dir():
            write_origins(ds_dir / "origins" / split / f"{stem}.txt", origins)
        n_img += 1
    write_data_yaml(ds_dir / f"data_{split}.yaml", ds_dir, split)
    return {"split": split, "images": n_img, "source": source}


def _lines(path: Path) -> list[str]:
    """The non-empty lines of a label or origins file ([] when there is none)."""
    return [line for line in path.read_text().split("\n") if line.strip()] if path.is_file() else []


#: Points per box edge carried into the panorama: its projection bends straight edges slightly.
EDGE_POINTS = 8
#: A carried box needs this share of its height inside the panorama's rows to stay ground truth.
MIN_INSIDE = 0.5


def panorama_boxes(boxes: np.ndarray, frame_hw: tuple[int, int], stitcher, fov_deg: float) -> np.ndarray:
    """Pixel boxes (N x 4, x1 y1 x2 y2) of a level frame of ``frame_hw`` with horizontal FOV ``fov_deg``, seen
    from the rig's optical centre looking ahead, as boxes of ``stitcher``'s panorama: the box around the
    projections of points along each edge."""
    from tls_assist.preprocessing.rig import focal_from_fov

    h, w = frame_hw
    f = focal_from_fov(w, fov_deg)
    t = np.linspace(0.0, 1.0, EDGE_POINTS)
    out = np.zeros((len(boxes), 4))
    for i, (x1, y1, x2, y2) in enumerate(np.asarray(boxes, float)):
        xs = np.concatenate([x1 + (x2 - x1) * t, x1 + (x2 - x1) * t, np.full_like(t, x1), np.full_like(t, x2)])
        ys = np.concatenate([np.full_like(t, y1), np.full_like(t, y2), y1 + (y2 - y1) * t, y1 + (y2 - y1) * t])
        points = [stitcher.panorama_point(((x - w / 2) / f, (y - h / 2) / f, 1.0)) for x, y in zip(xs, ys)]
        uv = np.array([p for p in points if p is not None])
        out[i] = (uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max())
    return out


def build_panorama_variant(ds_dir: str | Path, source: str = "val", fov_deg: float | None = None) -> dict:
    """The held-out frames of ``images/<source>`` as the shipped rig's stitched panorama shows them (the
    pipeline's own preprocessing: three views re-projected from the frame as the benchmark makes them, BGRA,
    stitched), labels carried along (:func:`panorama_boxes`; a box with less than ``MIN_INSIDE`` of its height
    inside the panorama is left out with its origin), as ``images/<source>_panorama`` (PNG) and its
    ``data_*.yaml``. ``fov_deg``: the frames' FOV, CARLA's default 90 degrees as the benchmark assumes."""
    from tls_assist.benchmark.frames import SOURCE_FOV_DEG, three_view
    from tls_assist.config import PreprocessingConfig
    from tls_assist.preprocessing import GeometricStitcher, Preprocessor

    fov_deg = SOURCE_FOV_DEG if fov_deg is None else float(fov_deg)
    ds_dir = Path(ds_dir)
    split = f"{source}_panorama"
    _fresh_split_dirs(ds_dir, source, split)
    pre_cfg = PreprocessingConfig(colour_order="bgra", dark_below=0.0)  # the frames' pixels, not brightened
    preprocessor, stitcher = Preprocessor(pre_cfg), GeometricStitcher(pre_cfg)
    n_img, n_box, n_dropped = 0, 0, 0
    for path in sorted((ds_dir / "images" / source).glob("*.jpg")):
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise FileNotFoundError(path)
        prepared = preprocessor.prepare(*three_view(img, pre_cfg.rig, "reproject", fov_deg).views)
        pano = prepared.image
        ph, pw = pano.shape[:2]
        h, w = img.shape[:2]
        lines = _lines(ds_dir / "labels" / source / f"{path.stem}.txt")
        tokens = _lines(ds_dir / "origins" / source / f"{path.stem}.txt")
        tokens = tokens if len(tokens) == len(lines) else ["-"] * len(lines)
        rows = [line.split() for line in lines]
        boxes = np.array([[(float(x) - float(bw) / 2) * w, (float(y) - float(bh) / 2) * h,
                           (float(x) + float(bw) / 2) * w, (float(y) + float(bh) / 2) * h]
                          for _, x, y, bw, bh in rows]).reshape(-1, 4)
        carried = panorama_boxes(boxes, (h, w), stitcher, fov_deg)
        label_lines, origins = [], []
        for (cls, *_), token, (x1, y1, x2, y2) in zip(rows, tokens, carried):
            cy1, cy2 = max(y1, 0.0), min(y2, float(ph))
            if cy2 - cy1 < MIN_INSIDE * (y2 - y1):
                n_dropped += 1
                continue
            x1, x2 = max(x1, 0.0), min(x2, float(pw))
            label_lines.append(f"{cls} {(x1 + x2) / 2 / pw:.6f} {(cy1 + cy2) / 2 / ph:.6f} {(x2 - x1) / pw:.6f} "
                               f"{(cy2 - cy1) / ph:.6f}")
            origins.append(token)
        cv2.imwrite(str(ds_dir / "images" / split / f"{path.stem}.png"), cv2.cvtColor(pano, cv2.COLOR_RGB2BGR))
        (ds_dir / "labels" / split / f"{path.stem}.txt").write_text("".join(f"{line}\n" for line in label_lines))
        if (ds_dir / "origins" / source).is_dir():
            write_origins(ds_dir / "origins" / split / f"{path.stem}.txt", origins)
        n_img += 1
        n_box += len(label_lines)
    write_data_yaml(ds_dir / f"data_{split}.yaml", ds_dir, split)
    return {"split": split, "images": n_img, "boxes": n_box, "left_out": n_dropped, "fov_deg": fov_deg}
