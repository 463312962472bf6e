"""How large an object the detection stage still finds: held-out real signs (GTSRB tracks the models never
trained on) and real traffic-light heads (the ``tl_crops`` test split) pasted, one per frame, at a given height
into the repository's example CARLA frames enlarged to 1280x760, then the pipeline's detection stage as the
config builds it. Found = a detection of the right class with IoU >= 0.5 on the pasted box.

    python -m tls_assist.evaluation.large_objects                          # the shipped config
    python -m tls_assist.evaluation.large_objects --set detection.coarse_factor=0
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from tls_assist.types import LIGHT_STATES, iou

FRAME_HW = (760, 1280)
TOP = 40  # the pasted object's top row: lights and signs stand above the road, in the rows the detector sees


def _sources(data_root: Path, per_class: int, seed: int) -> list:
    from tls_assist.training.compose import load_gtsrb, load_real_lights, read_gtsrb_labels, split_gtsrb_tracks

    gtsrb = data_root / "gtsrb_crops"
    held_out = split_gtsrb_tracks(read_gtsrb_labels(gtsrb))["val"]
    pool = load_gtsrb(gtsrb, held_out) + [s for s in load_real_lights(data_root / "tl_crops", "test")
                                          if s.cls in ("red", "green")]
    rng = np.random.default_rng(seed)
    out = []
    for cls in sorted({s.cls for s in pool}):
        mine = [s for s in pool if s.cls == cls]
        out += [mine[i] for i in sorted(rng.choice(len(mine), min(per_class, len(mine)), replace=False))]
    return out


def _pasted(background: np.ndarray, source, height: int) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """``background`` (BGR) with the source's object ``height`` px tall, centred, its top at row TOP; the box."""
    x1, y1, x2, y2 = source.roi
    scale = height / (y2 - y1)
    patch = cv2.resize(source.patch, (max(1, round(source.patch.shape[1] * scale)),
                                      max(1, round(source.patch.shape[0] * scale))), interpolation=cv2.INTER_LINEAR)
    ph, pw = patch.shape[:2]
    left, top = (FRAME_HW[1] - pw) // 2, TOP - round(y1 * scale)
    frame = background.copy()
    fy0, fx0 = max(0, top), max(0, left)
    fy1, fx1 = min(FRAME_HW[0], top + ph), min(FRAME_HW[1], left + pw)
    part = patch[fy0 - top:fy1 - top, fx0 - left:fx1 - left]
    alpha = part[..., 3:4].astype(np.float32) / 255.0
    frame[fy0:fy1, fx0:fx1] = (alpha * part[..., :3] + (1 - alpha) * frame[fy0:fy1, fx0:fx1]).astype(np.uint8)
    box = (left + x1 * scale, top + y1 * scale, left + x2 * scale, top + y2 * scale)
    return frame, box


def measure(detector, sources: Sequence, backgrounds: Sequence[np.ndarray], heights: Sequence[int]
            ) -> dict[str, Any]:
    """{height: {family: {"found": n, "of": n}}} for ``detector`` (RGB in, detections out)."""
    table: dict[str, Any] = {}
    for height in heights:
        row = {"signs": {"found": 0, "of": 0}, "lights": {"found": 0, "of": 0}}
        for k, source in enumerate(sources):
            if TOP + height > FRAME_HW[0]:
                continue
            frame, box = _pasted(backgrounds[k % len(backgrounds)], source, height)
            found = detector.detect(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
            cell = row["lights" if source.cls in LIGHT_STATES else "signs"]
            cell["of"] += 1
            cell["found"] += any(d.cls == source.cls and iou(d.box, box) >= 0.5 for d in found)
        table[str(height)] = row
    return table


def main(argv: Sequence[str] | None = None) -> int:
    from tls_assist.benchmark.frames import example_frames
    from tls_assist.cli.main import add_pipeline_options, pipeline_overrides
    from tls_assist.errors import TlsAssistError
    from tls_assist.pipeline import Pipeline
    from tls_assist.training.dataset import default_data_root

    ap = argparse.ArgumentParser(prog="python -m tls_assist.evaluation.large_objects",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--heights", type=int, nargs="+", default=[120, 240, 360, 480], help="object heights, px")
    ap.add_argument("--per-class", type=int, default=12, help="objects per class (stop, yield, 30, 60; red, green)")
    ap.add_argument("--data-root", type=Path, default=None, help="the data packs (default: shared/data)")
    add_pipeline_options(ap)
    ap.add_argument("--json", metavar="FILE", help="write the table as JSON here too")
    a = ap.parse_args(list(argv) if argv is not None else None)
    try:
        pipeline = Pipeline.from_config(a.config, **pipeline_overrides(a))
        root = a.data_root or Path(default_data_root())
        sources = _sources(root, a.per_class, seed=0)
    except (TlsAssistError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    backgrounds = [cv2.resize(cv2.imread(str(p)), FRAME_HW[::-1]) for p in example_frames()]
    detector = pipeline.detectors.get("signs") or pipeline.detectors["lights"]
    table = measure(detector, sources, backgrounds, a.heights)
    print("| object height (px) | signs found | lights found |\n|---|---|---|")
    for height, row in table.items():
        print(f"| {height} | {row['signs']['found']} / {row['signs']['of']} | "
              f"{row['lights']['found']} / {row['lights']['of']} |")
    if a.json:
        Path(a.json).write_text(json.dumps({"settings": a.set, "table": table}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
