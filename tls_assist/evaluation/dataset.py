"""Read a YOLO-format evaluation set: an Ultralytics ``data.yaml`` and a split, or a folder of images + labels.

* ``data.yaml``: ``path`` (relative paths are read from the YAML's folder), split keys (``train`` / ``val`` /
  ``test``) naming a folder, a ``.txt`` list of images or a list of either, and ``names`` (dict or list).
  ``--split`` is such a key; when it is not one, it is taken as a folder ``images/<split>`` (or a path) under
  ``path``, e.g. ``--split val_tiles``.
* A folder: ``DIR/images/<split>`` + ``DIR/labels/<split>``, or ``DIR/images`` + ``DIR/labels``, or images with
  their ``.txt`` next to them / in ``DIR/labels``. Class names from a ``data.yaml`` or ``classes.txt`` in the
  folder, else the ones given, else tls-assist's class order (``ALL_CLASSES``).
* Labels: ``cls xc yc w h`` normalised (Ultralytics); polygon rows (``cls x1 y1 x2 y2 ...``) become their
  bounding box. The label file of ``.../images/<s>/x.jpg`` is ``.../labels/<s>/x.txt`` (Ultralytics' rule).
  A class id that is not a whole number >= 0, or a coordinate that is not finite or lies outside [0, 1] (by more
  than ``COORD_TOLERANCE``, exporters round), is an error naming the file and line; so is a text file (label,
  data.yaml, classes.txt, image list) that is not UTF-8.
* Optional sign origins: ``.../origins/<s>/x.txt`` with one token per label line (``icon``, ``gtsrb``, ``-``);
  when present, sign targets are checked per origin. (The dataset builder does not write these yet.)

Class names map by NAME onto the model's classes (see :func:`map_classes`), never by id; other datasets' usual
names too (``CLASS_ALIASES``: COCO's ``stop sign``, ``speed_limit_30``), and the generic ``traffic_light`` /
``traffic_sign`` of sets without states or sign types (the CARLA data pack's) are scored by family.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Mapping, Sequence

import cv2
import numpy as np
import yaml

from tls_assist.errors import InputError
from tls_assist.types import ALL_CLASSES, GENERIC_CLASSES

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".webp", ".tif", ".tiff")

#: How far a normalised label coordinate may lie outside [0, 1]: exporters round (a box touching the border can
#: read 1.0000004 or -0.0000002).
COORD_TOLERANCE = 1e-3

#: What a label line must be, quoted by every error about one.
LABEL_LINE = ("a YOLO label line is 'cls xc yc w h' (or a polygon 'cls x1 y1 x2 y2 ...'): a whole class id >= 0, "
              "then coordinates normalised to [0, 1]")


def read_text(path: Path, what: str) -> str:
    """``path`` as UTF-8 text; unreadable or not UTF-8 is an InputError naming the file (``what`` it is)."""
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot read {what} {path}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{what} {path} is not UTF-8 text (byte {exc.start}): save it as UTF-8 (or remove it if "
                         "it is not a text file)") from None


@dataclass
class Sample:
    """One image with its labels; boxes are normalised until :meth:`load` scales them to the image."""

    image_path: Path
    label_path: Path | None
    cls: np.ndarray  # (N,) dataset class ids
    boxes_norm: np.ndarray  # (N, 4) xc, yc, w, h in [0, 1]
    origins: list[str] | None = None

    def load(self) -> tuple[np.ndarray, np.ndarray]:
        """(RGB image, (N, 4) pixel boxes x1, y1, x2, y2)."""
        label = f" and its label file {self.label_path}" if self.label_path is not None else ""
        if not self.image_path.is_file():
            raise InputError(f"image {self.image_path} of the dataset does not exist: restore it, or remove it from "
                             f"the split's image list{label}")
        bgr = cv2.imread(str(self.image_path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise InputError(f"cannot read image {self.image_path} (not an image OpenCV can decode: corrupt, "
                             f"truncated or unreadable): replace it with a good copy, or remove it{label} from the "
                             "dataset")
        h, w = bgr.shape[:2]
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), to_pixels(self.boxes_norm, w, h)


@dataclass
class EvalDataset:
    root: Path
    split: str
    image_dirs: list[Path]
    names: list[str]  # dataset class id -> name
    samples: list[Sample] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)  # the other files read: data.yaml, classes.txt, image lists

    def input_files(self) -> Iterator[Path]:
        """Every file this dataset was read from (metadata, images, labels, origins): none may be overwritten."""
        yield from self.files
        for s in self.samples:
            yield s.image_path
            if s.label_path is not None:
                yield s.label_path
                op = _origin_path(s.label_path)
                if op is not None and s.origins is not None:
                    yield op

    def __len__(self) -> int:
        return len(self.samples)

    def __iter__(self) -> Iterator[Sample]:
        return iter(self.samples)

    def describe(self) -> dict:
        n_boxes = sum(len(s.cls) for s in self.samples)
        return {"root": str(self.root), "split": self.split, "image_dirs": [str(p) for p in self.image_dirs],
                "images": len(self.samples), "boxes": n_boxes, "names": self.names, "notes": self.notes}


def to_pixels(boxes_norm: np.ndarray, w: int, h: int) -> np.ndarray:
    b = np.asarray(boxes_norm, dtype=np.float64).reshape(-1, 4)
    xc, yc, bw, bh = b[:, 0] * w, b[:, 1] * h, b[:, 2] * w, b[:, 3] * h
    return np.stack([xc - bw / 2, yc - bh / 2, xc + bw / 2, yc + bh / 2], axis=1)


def normalise_name(name: object) -> str:
    """YAML reads an unquoted ``off`` as False; names compare lower-case with spaces/dashes as underscores."""
    if name is False:
        return "off"
    if name is True:
        return "on"
    return str(name).strip().lower().replace(" ", "_").replace("-", "_")


def read_names(raw: object) -> list[str]:
    if isinstance(raw, Mapping):
        try:
            ids = sorted(int(k) for k in raw)
        except (TypeError, ValueError):
            raise InputError(f"data.yaml names must map integer ids to names, got keys {list(raw)[:5]}") from None
        table = {int(k): v for k, v in raw.items()}
        return [normalise_name(table[i]) if i in table else f"class_{i}" for i in range(ids[-1] + 1)] if ids else []
    if isinstance(raw, (list, tuple)):
        return [normalise_name(n) for n in raw]
    raise InputError(f"data.yaml names must be a list or a mapping id -> name, got {type(raw).__name__}")


def read_label_file(path: Path | None) -> tuple[np.ndarray, np.ndarray]:
    """(cls (N,), boxes (N, 4) normalised xc yc w h); a missing file is an image without objects."""
    cls: list[int] = []
    boxes: list[list[float]] = []
    if path is not None and path.is_file():
        for lineno, line in enumerate(read_text(path, "label file").splitlines(), 1):
            parts = line.split()
            if not parts:
                continue
            try:
                values = [float(v) for v in parts]
            except ValueError:
                raise InputError(f"{path}:{lineno}: label line is not numeric: {line!r}; {LABEL_LINE}") from None
            if not (len(values) == 5 or len(values) >= 7 and len(values) % 2 == 1):
                raise InputError(f"{path}:{lineno}: expected 'cls xc yc w h' (or a polygon), got {line!r}; "
                                 f"{LABEL_LINE}")
            problem = _label_problem(values)
            if problem:
                raise InputError(f"{path}:{lineno}: {problem} in {line!r}; {LABEL_LINE}: fix or remove the line")
            if len(values) == 5:
                box = values[1:]
            else:  # polygon
                xs, ys = np.array(values[1::2]), np.array(values[2::2])
                box = [(xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2, xs.max() - xs.min(), ys.max() - ys.min()]
            cls.append(int(values[0]))
            boxes.append(box)
    return np.asarray(cls, np.int64), np.asarray(boxes, np.float64).reshape(-1, 4)


def _label_problem(values: Sequence[float]) -> str | None:
    """What is wrong with the numbers of one label line (class id, then normalised coordinates), None if nothing."""
    c = values[0]
    if not math.isfinite(c) or c != int(c):
        return f"class id {c} is not a whole number"
    if c < 0:
        return f"class id {int(c)} is negative"
    for v in values[1:]:
        if not math.isfinite(v):
            return f"coordinate {v} is not a finite number"
        if not -COORD_TOLERANCE <= v <= 1 + COORD_TOLERANCE:
            return f"coordinate {v} lies outside [0, 1] (is the label in pixels, not normalised?)"
    return None


def label_path_for(image: Path) -> Path:
    """Ultralytics' rule: the last ``/images/`` in the path becomes ``/labels/``, suffix ``.txt``."""
    s = str(image)
    a, b = f"{os.sep}images{os.sep}", f"{os.sep}labels{os.sep}"
    if a in s:
        head, _, tail = s.rpartition(a)
        return Path(head + b + tail).with_suffix(".txt")
    return image.with_suffix(".txt")


def _origin_path(label: Path) -> Path | None:
    s = str(label)
    a = f"{os.sep}labels{os.sep}"
    if a not in s:
        return None
    head, _, tail = s.rpartition(a)
    return Path(head + f"{os.sep}origins{os.sep}" + tail)


def _images_in(d: Path) -> list[Path]:
    return sorted(p for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())


def _make_samples(images: Sequence[Path], label_dir: Path | None = None) -> list[Sample]:
    samples = []
    for im in images:
        lp = (label_dir / (im.stem + ".txt")) if label_dir is not None else label_path_for(im)
        if label_dir is None and not lp.is_file() and (im.with_suffix(".txt")).is_file():
            lp = im.with_suffix(".txt")
        cls, boxes = read_label_file(lp)
        origins = None
        op = _origin_path(lp)
        if op is not None and op.is_file():
            tokens = [t.strip() for t in read_text(op, "origins file").splitlines() if t.strip()]
            if len(tokens) != len(cls):
                raise InputError(f"{op} has {len(tokens)} origin lines but {lp} has {len(cls)} labels")
            origins = ["" if t == "-" else t for t in tokens]
        samples.append(Sample(im, lp if lp.is_file() else None, cls, boxes, origins))
    return samples


def _resolve_split_entry(root: Path, entry: object, read: list[Path] | None = None) -> list[Path]:
    """The images a split entry names; the image lists read are appended to ``read``."""
    entries = entry if isinstance(entry, list) else [entry]
    images: list[Path] = []
    for e in entries:
        p = Path(str(e))
        p = p if p.is_absolute() else root / p
        if p.is_dir():
            images += _images_in(p)
        elif p.is_file() and p.suffix == ".txt":
            if read is not None:
                read.append(p)
            for line in read_text(p, "image list").splitlines():
                line = line.strip()
                if line:
                    q = Path(line)  # Ultralytics: "./x" is relative to the list's folder
                    if not q.is_absolute():
                        q = p.parent / q if line.startswith("./") or (p.parent / q).exists() else root / q
                    images.append(q)
        else:
            raise InputError(f"split entry {e!r} resolves to {p}, which is neither a folder nor a .txt image list")
    return images


def _read_yaml(path: Path) -> object:
    text = read_text(path, "dataset YAML")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1}: {getattr(exc, 'problem', None) or exc})" \
            if mark is not None else f" ({' '.join(str(exc).split())})"
        raise InputError(f"{path} is not valid YAML{where}: fix the file (an Ultralytics data.yaml has 'path', "
                         "split keys such as 'val' and 'names')") from None


def load_yolo_yaml(path: Path, split: str = "val") -> EvalDataset:
    data = _read_yaml(path)
    if not isinstance(data, Mapping) or "names" not in data:
        raise InputError(f"{path} is not an Ultralytics data.yaml (needs at least 'names' and a split key)")
    root = Path(str(data.get("path") or "."))
    if not root.is_absolute():
        root = (path.parent / root).resolve()
    if not root.is_dir():
        alt = path.parent.resolve()  # a dataset copied elsewhere still works when data.yaml moved with it
        if (alt / "images").is_dir():
            root = alt
        else:
            raise InputError(f"{path}: dataset folder {root} does not exist")
    names = read_names(data["names"])
    notes = []
    files = [path]
    if split in data and split not in ("path", "names", "nc"):
        images = _resolve_split_entry(root, data[split], files)
        dirs = [Path(str(e)) if Path(str(e)).is_absolute() else root / str(e)
                for e in (data[split] if isinstance(data[split], list) else [data[split]])]
        notes.append(f"split {split!r} = {data[split]} (from {path.name})")
    else:
        cand = [root / "images" / split, root / split]
        d = next((c for c in cand if c.is_dir()), None)
        if d is None:
            keys = [k for k in data if k not in ("path", "names", "nc", "download")]
            raise InputError(f"{path}: split {split!r} is neither a key ({', '.join(map(str, keys))}) nor a folder "
                             f"{cand[0]}")
        images, dirs = _images_in(d), [d]
        notes.append(f"split {split!r} = folder {d}")
    if not images:
        raise InputError(f"{path}: split {split!r} holds no images")
    return EvalDataset(root, split, dirs, names, _make_samples(images), notes, files)


def load_folder(folder: Path, split: str = "val", names: Sequence[str] | None = None) -> EvalDataset:
    notes: list[str] = []
    label_dir: Path | None = None
    if (folder / "images" / split).is_dir():
        image_dir = folder / "images" / split
    elif (folder / "images").is_dir():
        image_dir = folder / "images"
    else:
        image_dir = folder
        if (folder / "labels").is_dir():
            label_dir = folder / "labels"
    images = _images_in(image_dir)
    if not images:
        raise InputError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {image_dir}")
    found_names: list[str] | None = None
    files: list[Path] = []
    for cand in (folder / "data.yaml", folder / "classes.txt", folder / "labels" / "classes.txt",
                 (label_dir or label_path_for(images[0]).parent) / "classes.txt"):
        if cand.is_file():
            files.append(cand)
            if cand.suffix == ".yaml":
                raw = _read_yaml(cand)
                if isinstance(raw, Mapping) and "names" in raw:
                    found_names = read_names(raw["names"])
            else:
                found_names = [normalise_name(line) for line in read_text(cand, "class names file").splitlines()
                               if line.strip()]
            if found_names is not None:
                notes.append(f"class names from {cand}")
                break
    if names:
        found_names = [normalise_name(n) for n in names]
        notes.append("class names given on the command line")
    if found_names is None:
        found_names = list(ALL_CLASSES)
        notes.append("no data.yaml / classes.txt: label ids read as tls-assist's class order " + ", ".join(ALL_CLASSES))
    return EvalDataset(folder, split, [image_dir], found_names, _make_samples(images, label_dir), notes, files)


def load_dataset(data: str | Path, split: str = "val", names: Sequence[str] | None = None) -> EvalDataset:
    """A data.yaml (+ split) or a folder of images and labels."""
    p = Path(data)
    if p.is_file() and p.suffix in (".yaml", ".yml"):
        ds = load_yolo_yaml(p, split)
        if names:
            ds.names = [normalise_name(n) for n in names]
            ds.notes.append("class names given on the command line replace data.yaml's")
        return ds
    if p.is_dir():
        return load_folder(p, split, names)
    raise InputError(f"--data {data}: expected a data.yaml file or a folder of images and labels")


#: Other datasets' names for tls-assist's classes (after :func:`normalise_name`): COCO's ``stop sign``, the
#: usual spellings of the generic families (``types.GENERIC_CLASSES``).
CLASS_ALIASES: dict[str, str] = {
    "trafficlight": "traffic_light", "traffic_lights": "traffic_light", "light": "traffic_light",
    "trafficsign": "traffic_sign", "traffic_signs": "traffic_sign", "sign": "traffic_sign",
    "stop_sign": "stop", "yield_sign": "yield", "give_way": "yield",
    "speed_limit_30": "speed_30", "speed_limit_60": "speed_60", "speed_limit_90": "speed_90",
}


@dataclass
class ClassMap:
    """Dataset class id -> evaluation class index (-1 = not evaluated). The evaluation classes are the model's,
    then the generic families the dataset labels (``traffic_light``, ``traffic_sign``: ground truth only)."""

    to_model: np.ndarray
    eval_classes: list[str]
    unmapped: dict[str, int]  # dataset names the model does not know -> number of boxes (dropped)
    absent: list[str]  # model classes without any GT box (outside the generic families)
    generic: dict[str, int] = field(default_factory=dict)  # generic family -> number of boxes

    def notes(self) -> list[str]:
        out = []
        for name, n in self.generic.items():
            what = "light state" if name == "traffic_light" else "sign type"
            row = "light (any state)" if name == "traffic_light" else "sign (any type)"
            out.append(f"{name} boxes name no {what} ({n} boxes): they are scored class-agnostically, in the "
                       f"'{row}' rows, and stay out of the per-class rows"
                       + (" and the state confusion; generic light boxes can include heads seen from the back "
                          "or side, which the detector is built not to report" if name == "traffic_light" else ""))
        if self.unmapped:
            out.append("dataset classes the model does not know (their boxes are dropped, so detections on them "
                       "count as false positives): "
                       + ", ".join(f"{k} ({v} boxes)" for k, v in self.unmapped.items()))
        if self.absent:
            out.append("model classes with no ground truth in this split (AP undefined; their predictions "
                       "still count as false positives): " + ", ".join(self.absent))
        return out


def canonical_name(name: str) -> str:
    """A dataset's class name as tls-assist calls it (``CLASS_ALIASES``), else unchanged."""
    name = normalise_name(name)
    return CLASS_ALIASES.get(name, name)


def map_classes(dataset: EvalDataset, model_classes: Sequence[str]) -> ClassMap:
    """Map the dataset's classes by name (aliases included) onto the model's, and its generic family labels onto
    extra ground-truth-only classes after them."""
    model = [normalise_name(c) for c in model_classes]
    names = [canonical_name(n) for n in dataset.names]
    generic = [g for g, members in GENERIC_CLASSES.items() if g in names and set(members) & set(model)]
    eval_classes = list(model_classes) + generic
    to_model = np.array([model.index(n) if n in model else len(model) + generic.index(n) if n in generic else -1
                         for n in names], dtype=np.int64)
    counts = np.zeros(max(len(dataset.names), 1), np.int64)
    for s in dataset.samples:
        bad = (s.cls < 0) | (s.cls >= len(dataset.names))
        if bad.any():
            raise InputError(f"{s.label_path}: class id {int(s.cls[bad][0])} outside data.yaml names "
                             f"(0..{len(dataset.names) - 1})")
        counts += np.bincount(s.cls, minlength=len(counts))[: len(counts)]
    if len(dataset.names) and (to_model < 0).all():
        raise InputError(f"none of the dataset's classes ({', '.join(dataset.names)}) is a class of the model "
                         f"({', '.join(model_classes)}) or a family of them ({', '.join(GENERIC_CLASSES)}); "
                         "names are matched by name")
    unmapped = {n: int(counts[i]) for i, n in enumerate(dataset.names) if to_model[i] < 0}
    present = {int(to_model[i]) for i in range(len(dataset.names)) if to_model[i] >= 0 and counts[i] > 0}
    covered = {c for g in generic for c in GENERIC_CLASSES[g]}
    absent = [c for i, c in enumerate(model_classes) if i not in present and normalise_name(c) not in covered]
    boxes = {g: int(sum(counts[i] for i, n in enumerate(names) if n == g)) for g in generic}
    return ClassMap(to_model, eval_classes, unmapped, absent, boxes)
