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
  (:mod:`panorama`), where every object appears at the front camera's focal length, about 1.6x its size in the
  frame;
* ``val_<corruption><severity>`` / ``val_tl_real_<corruption><severity>`` (only those asked for): the frames under
  one camera corruption of :mod:`corruptions` (``val_noise2``: sensor noise at severity 2).

Everything is seeded or a pure function of the built frames, like the dataset itself.
"""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path
from typing import Callable, Sequence

import cv2
import numpy as np

from tls_assist.training import carla_signs, compose, corruptions, panorama
from tls_assist.training.dataset import (VAL_TOWNS, DatasetConfig, gtsrb_tracks, list_carla, load_carla_frame,
                                         read_yolo_labels, write_data_yaml, write_origins, yolo_lines)
from tls_assist.types import ALL_CLASSES, LIGHT_STATES

#: Sizes of the resized held-out sets :func:`build_val_variants` writes by default.
VAL_SCALES = (0.5,)


def build_val_variants(ds_dir: str | Path, cfg: DatasetConfig, only_missing: bool = False,
                       scales: Sequence[float] = VAL_SCALES,
                       corrupted: Sequence[tuple[str, int]] = ()) -> None:
    """The extra held-out sets :func:`build_val_variant` (one per origin of the pasted objects),
    :func:`build_scaled_variant` (one per size in ``scales``, of the frames and of those with real heads),
    :func:`build_paired_variant` (the full-size frames, the real-head set and each resized set side by side) and
    :func:`build_panorama_variant` (the full-size frames and the real-head set as the rig's panorama) and
    :func:`build_corrupted_variant` (both under each (corruption, severity) of ``corrupted``)."""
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
    for name, level in corrupted:
        for source in ("val", "val_tl_real"):
            split = corruptions.corrupted_split(source, name, level)
            if not (only_missing and (ds_dir / f"data_{split}.yaml").exists()):
                build_corrupted_variant(ds_dir, name, level, source, cfg.seed)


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
    tracks = gtsrb_tracks(cfg)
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
        fr = load_carla_frame(cdir / "images", cdir / "labels", stem, sign_types=types,
                              unboxed_heads=cfg.unboxed_heads)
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
    write_data_yaml(ds_dir / f"data_{split}.yaml", split)
    return {"split": split, "images": n_img, "boxes": {c: counts.get(c, 0) for c in ALL_CLASSES}}


def _fresh_split_dirs(ds_dir: Path, source: str, split: str) -> None:
    """Empty ``images`` / ``labels`` / ``origins`` folders for ``split``, one for each that ``source`` has."""
    for sub in ("images", "labels", "origins"):
        if (ds_dir / sub / source).is_dir():
            d = ds_dir / sub / split
            if d.exists():
                shutil.rmtree(d)
            d.mkdir(parents=True)


def _split_frame_by_frame(ds_dir: Path, source: str, split: str,
                          write: Callable[[int, Path, np.ndarray], None]) -> int:
    """A fresh ``split`` made frame by frame from ``images/<source>``: ``write(index, path, frame)`` writes each
    frame's new image, its labels and origins are copied unchanged (YOLO labels are relative), then the split's
    ``data_*.yaml``. Returns how many frames."""
    _fresh_split_dirs(ds_dir, source, split)
    n_img = 0
    for index, path in enumerate(sorted((ds_dir / "images" / source).glob("*.jpg"))):
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise FileNotFoundError(path)
        write(index, path, img)
        for sub in ("labels", "origins"):
            label = ds_dir / sub / source / f"{path.stem}.txt"
            if label.is_file():
                shutil.copy(label, ds_dir / sub / split / label.name)
        n_img += 1
    write_data_yaml(ds_dir / f"data_{split}.yaml", split)
    return n_img


def build_scaled_variant(ds_dir: str | Path, scale: float, source: str = "val") -> dict:
    """The held-out frames of ``images/<source>`` resized by ``scale`` (INTER_AREA), labels unchanged (YOLO
    labels are relative), as ``images/<source>_x<scale>`` and ``data_<source>_x<scale>.yaml`` (``val_x0.5``):
    at 0.5 the held-out town's 15-50 px lights become the 8-25 px lights a 10-15 px target needs, of which the
    full-size frames hold one."""
    split = f"{source}_x{scale:g}"

    def resized(index: int, path: Path, img: np.ndarray) -> None:
        size = (max(1, round(img.shape[1] * scale)), max(1, round(img.shape[0] * scale)))
        cv2.imwrite(str(Path(ds_dir) / "images" / split / path.name),
                    cv2.resize(img, size, interpolation=cv2.INTER_AREA), [cv2.IMWRITE_JPEG_QUALITY, 95])

    n_img = _split_frame_by_frame(Path(ds_dir), source, split, resized)
    return {"split": split, "images": n_img, "scale": scale}


def build_corrupted_variant(ds_dir: str | Path, name: str, level: int, source: str = "val", seed: int = 0) -> dict:
    """The held-out frames of ``images/<source>`` under the camera corruption ``name`` at severity ``level``
    (:data:`corruptions.CORRUPTIONS`, each frame's draws seeded by ``seed``, the corruption and the frame's
    index), labels and origins unchanged, as ``images/<source>_<name><level>`` (PNG: nothing added but the
    corruption) and its ``data_*.yaml``."""
    corruption = corruptions.CORRUPTIONS[name]
    split = corruptions.corrupted_split(source, name, level)

    def corrupted(index: int, path: Path, img: np.ndarray) -> None:
        out = corruption(img, level, corruptions.corruption_seed(seed, name, level, index))
        cv2.imwrite(str(Path(ds_dir) / "images" / split / f"{path.stem}.png"), out, [cv2.IMWRITE_PNG_COMPRESSION, 1])

    n_img = _split_frame_by_frame(Path(ds_dir), source, split, corrupted)
    return {"split": split, "images": n_img, "corruption": name, "severity": level,
            "parameter": corruption.parameters[level - 1]}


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
    write_data_yaml(ds_dir / f"data_{split}.yaml", split)
    return {"split": split, "images": n_img, "source": source}


def _lines(path: Path) -> list[str]:
    """The non-empty lines of a label or origins file ([] when there is none)."""
    return [line for line in path.read_text().split("\n") if line.strip()] if path.is_file() else []


def build_panorama_variant(ds_dir: str | Path, source: str = "val", fov_deg: float | None = None) -> dict:
    """The held-out frames of ``images/<source>`` as the shipped rig's stitched panorama shows them
    (:func:`panorama.as_panorama`: the pipeline's own preprocessing of three views re-projected from the frame),
    labels and origins carried along (a box mostly outside the panorama is left out with its origin), as
    ``images/<source>_panorama`` (PNG) and its ``data_*.yaml``. ``fov_deg``: the frames' FOV, CARLA's default 90
    degrees as the benchmark assumes."""
    ds_dir = Path(ds_dir)
    split = f"{source}_panorama"
    _fresh_split_dirs(ds_dir, source, split)
    n_img, n_box, n_dropped = 0, 0, 0
    for path in sorted((ds_dir / "images" / source).glob("*.jpg")):
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise FileNotFoundError(path)
        h, w = img.shape[:2]
        rows = read_yolo_labels(ds_dir / "labels" / source / f"{path.stem}.txt")
        tokens = _lines(ds_dir / "origins" / source / f"{path.stem}.txt")
        tokens = tokens if len(tokens) == len(rows) else ["-"] * len(rows)
        boxes = [((x - bw / 2) * w, (y - bh / 2) * h, (x + bw / 2) * w, (y + bh / 2) * h) for _, (x, y, bw, bh) in rows]
        pano, carried, kept = panorama.as_panorama(img, boxes, fov_deg)
        cv2.imwrite(str(ds_dir / "images" / split / f"{path.stem}.png"), pano)
        (ds_dir / "labels" / split / f"{path.stem}.txt").write_text(
            yolo_lines([(ALL_CLASSES[rows[i][0]], b) for i, b in zip(kept, carried)], pano.shape[1], pano.shape[0]))
        if (ds_dir / "origins" / source).is_dir():
            write_origins(ds_dir / "origins" / split / f"{path.stem}.txt", [tokens[i] for i in kept])
        n_img += 1
        n_box += len(kept)
        n_dropped += len(rows) - len(kept)
    write_data_yaml(ds_dir / f"data_{split}.yaml", split)
    return {"split": split, "images": n_img, "boxes": n_box, "left_out": n_dropped,
            "fov_deg": panorama.source_fov(fov_deg)}
