"""Whole real photographs through the pipeline: the GTSRB sign crops and the ``tl_crops`` traffic-light heads,
each photo one object that fills it, each read as ``tls-assist run <folder> --no-validation`` reads it (every
photo on its own). Right = the sign (GTSRB) or light state (``tl_crops``) the frame reports is the photo's class.
Counted apart: the held-out photos, which no shipped model trained on (the GTSRB tracks the dataset builder
holds out, the ``tl_crops`` test split), and all of them (training photos included: only comparisons count).

    python -m tls_assist.evaluation.photos                                  # the shipped config
    python -m tls_assist.evaluation.photos --set preprocessing.dark_below=0
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import cv2

#: the packs and the field of a frame's result that names a photo's object
PACKS = {"gtsrb_crops": "sign", "tl_crops": "light"}


@dataclass(frozen=True)
class Photo:
    pack: str
    cls: str
    path: Path
    held_out: bool


def photos(data_root: Path) -> list[Photo]:
    """Every photo of the two packs, with whether the shipped models' training held it out (the GTSRB split is
    the dataset builder's default)."""
    from tls_assist.training.compose import read_gtsrb_labels
    from tls_assist.training.dataset import DatasetConfig, gtsrb_tracks

    gtsrb, tl = data_root / "gtsrb_crops", data_root / "tl_crops"
    rows = read_gtsrb_labels(gtsrb)
    held_out = gtsrb_tracks(DatasetConfig(data_root=str(data_root)))["val"]
    out = [Photo("gtsrb_crops", r["cls"], gtsrb / r["file"], (r["cls"], r["track"]) in held_out) for r in rows]
    with open(tl / "manifest.csv", newline="") as fh:
        out += [Photo("tl_crops", r["cls"], tl / r["file"], r["package_split"] == "test") for r in csv.DictReader(fh)]
    return out


def first_of_each_class(chosen: Sequence[Photo], limit: int) -> list[Photo]:
    """The first ``limit`` photos of each pack's class, in order."""
    taken: Counter = Counter()
    out = []
    for photo in chosen:
        taken[photo.pack, photo.cls] += 1
        if taken[photo.pack, photo.cls] <= limit:
            out.append(photo)
    return out


def score(pipeline, chosen: Iterable[Photo]) -> dict[str, Any]:
    """{pack: {class: {"right", "of", "held_out_right", "held_out_of"}}}: ``pipeline.step`` on each photo as
    OpenCV decodes it (BGR: a pipeline with ``preprocessing.colour_order`` bgr, as the CLI's), after
    ``pipeline.reset`` so that no photo is read in the light of another."""
    table: dict[str, Any] = {}
    for photo in chosen:
        bgr = cv2.imread(str(photo.path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(f"cannot read photo {photo.path}")
        pipeline.reset()
        result = pipeline.step(bgr)
        right = getattr(result, PACKS[photo.pack]) == photo.cls
        cell = table.setdefault(photo.pack, {}).setdefault(
            photo.cls, {"right": 0, "of": 0, "held_out_right": 0, "held_out_of": 0})
        cell["right"] += right
        cell["of"] += 1
        cell["held_out_right"] += right and photo.held_out
        cell["held_out_of"] += photo.held_out
    return table


def render(table: dict[str, Any]) -> str:
    lines = ["| pack | class | right (all) | right (held out) |", "|---|---|---|---|"]
    for pack, classes in table.items():
        total = {k: sum(c[k] for c in classes.values()) for k in ("right", "of", "held_out_right", "held_out_of")}
        for cls, c in [*classes.items(), ("**all**", total)]:
            lines.append(f"| {pack} | {cls} | {c['right']} / {c['of']} | {c['held_out_right']} / {c['held_out_of']} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    from tls_assist.cli.main import add_pipeline_options, pipeline_overrides
    from tls_assist.errors import TlsAssistError
    from tls_assist.pipeline import Pipeline
    from tls_assist.training.dataset import default_data_root

    ap = argparse.ArgumentParser(prog="python -m tls_assist.evaluation.photos", description=__doc__.split("\n\n")[0])
    ap.add_argument("--data-root", type=Path, default=None, help="the data packs (default: shared/data)")
    ap.add_argument("--limit", type=int, default=None, help="at most this many photos per class (quick checks)")
    add_pipeline_options(ap)
    ap.add_argument("--json", metavar="FILE", help="write the table as JSON here too")
    a = ap.parse_args(list(argv) if argv is not None else None)
    try:
        overrides = {**pipeline_overrides(a), "lights.validation": False, "preprocessing.colour_order": "bgr"}
        pipeline = Pipeline.from_config(a.config, **overrides)
        chosen = photos(a.data_root or Path(default_data_root()))
        if a.limit is not None:
            chosen = first_of_each_class(chosen, a.limit)
        table = score(pipeline, chosen)
    except (TlsAssistError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(render(table))
    if a.json:
        Path(a.json).write_text(json.dumps({"settings": a.set, "table": table}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
