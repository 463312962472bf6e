"""CARLA's own traffic signs, typed by eye: positives for training and a held-out set of real CARLA renders.

The CARLA data pack boxes its signs as a generic ``traffic_sign``, so the dataset builder used to mask them all,
and the detector learned signs only from pasted icons and GTSRB crops. On the held-out town's own signs it then
found 10 of 69 boxes (``tls-assist eval`` scores the pack's generic labels by family). ``carla_sign_types.json``
types the boxes whose digits can be read (22 of 95, all speed limits: the pack boxes no stop or yield sign);
the rest (backs, signs seen edge-on, rectangular signs of other designs, signs too
small to read) stay masked.

* :func:`sign_types`: the typed boxes, by (image stem, index among the frame's label lines).
* :func:`carla_sign_sources`: the typed signs of the given towns as paste sources (origin ``carla``), cut with a
  border of their own scene and feathered like GTSRB crops, so composites also show CARLA's rendering of a sign
  (its dim, blue-grey face, soft ring, pole) and not only the clean icon.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from tls_assist.training import compose

TYPES_FILE = Path(__file__).with_name("carla_sign_types.json")
#: Border of scene kept around a sign cut as a paste source, as a share of its size.
SOURCE_BORDER = 0.35


@lru_cache(maxsize=4)
def sign_types(path: Path = TYPES_FILE) -> dict[tuple[str, int], str]:
    """``{(image stem, label index): sign class}`` of the CARLA signs typed by eye."""
    doc = json.loads(Path(path).read_text())
    out = {}
    for key, entry in doc["labels"].items():
        stem, _, index = key.rpartition(":")
        out[(stem, int(index))] = entry["type"]
    return out


def carla_sign_sources(carla_dir: str | Path, towns: Sequence[str]) -> list[compose.PasteSource]:
    """The typed signs of ``towns`` as paste sources (origin ``carla``; track = the frame, one physical view)."""
    from tls_assist.training.dataset import CARLA_TRAFFIC_SIGN, carla_boxes

    carla_dir = Path(carla_dir)
    out = []
    for (stem, index), cls in sorted(sign_types().items()):
        if not stem.startswith(tuple(towns)):
            continue
        image = cv2.imread(str(carla_dir / "images" / f"{stem}.jpg"), cv2.IMREAD_COLOR)
        if image is None:
            raise FileNotFoundError(carla_dir / "images" / f"{stem}.jpg")
        boxes = {i: b for i, c, b, _ in carla_boxes(image, carla_dir / "labels" / f"{stem}.txt")
                 if c == CARLA_TRAFFIC_SIGN}
        if index not in boxes:
            raise ValueError(f"{TYPES_FILE.name}: {stem}:{index} is not a traffic_sign box of the CARLA pack")
        x1, y1, x2, y2 = boxes[index]
        pad = int(round(SOURCE_BORDER * max(x2 - x1, y2 - y1))) + 1
        H, W = image.shape[:2]
        cx1, cy1, cx2, cy2 = max(0, x1 - pad), max(0, y1 - pad), min(W, x2 + pad), min(H, y2 + pad)
        patch = image[cy1:cy2, cx1:cx2]
        roi = (x1 - cx1, y1 - cy1, x2 - cx1, y2 - cy1)
        alpha = compose.feather_alpha(patch.shape[0], patch.shape[1], roi)
        out.append(compose.PasteSource(cls, np.dstack([patch, alpha]), roi, "carla", stem))
    return out
