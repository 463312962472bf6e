"""Contact sheets of the derived light-state labels, for the check by eye the dataset's labels need: every CARLA
``traffic_light`` box of the chosen towns and every head the pack does not box (:mod:`carla_lights`), grouped
by the state :mod:`lamp_state` gives it (``ignored`` = no readable lit lamp, masked out of the training images),
100 crops per page, largest first.

    python -m tls_assist.training.label_sheets runs/label_sheets --towns Town01 Town03 Town04

``--relit`` draws instead every red and green head relit as amber (:mod:`relight`, the dataset's
``yellow_relight_p``), the synthetic yellow labels, for the same check.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from tls_assist.evaluation.contact_sheet import render_sheet
from tls_assist.training import carla_lights, lamp_state, relight
from tls_assist.cli.outputs import check_output_folder, refuse_overwriting
from tls_assist.errors import InputError
from tls_assist.training.dataset import CARLA_TRAFFIC_LIGHT, carla_boxes, default_data_root, list_carla

GROUPS = (*lamp_state.STATES, "ignored")
RELIT = "relit_yellow"
PER_PAGE = 100


@dataclass(frozen=True)
class LabelCase:
    """One labelled box on a sheet (``render_sheet`` draws any case with these fields)."""

    image: str
    box: tuple[float, float, float, float]
    state: str
    index: int  # the box's line in the frame's label file, so a correction can name it
    kind: str = "label"

    @property
    def height_px(self) -> float:
        return self.box[3] - self.box[1]

    def caption(self) -> tuple[str, str]:
        return f"{self.image.removesuffix('.jpg')}", f"#{self.index} h {self.height_px:.0f}px"


def light_labels(data_root: str | Path, towns: Sequence[str]) -> tuple[list[LabelCase], dict[str, object]]:
    """Every traffic-light box of ``towns`` with its derived state, and the frames' pixels (BGR) by name."""
    root = Path(data_root) / "carla_od"
    cases, pixels = [], {}
    for stem in list_carla(data_root):
        if stem.split("_")[0] not in towns:
            continue
        image = cv2.imread(str(root / "images" / f"{stem}.jpg"), cv2.IMREAD_COLOR)
        if image is None:
            raise FileNotFoundError(root / "images" / f"{stem}.jpg")
        for index, cls, box, state in carla_boxes(image, root / "labels" / f"{stem}.txt",
                                                  unboxed_heads=carla_lights.last_round()):
            if cls == CARLA_TRAFFIC_LIGHT:
                cases.append(LabelCase(f"{stem}.jpg", tuple(float(v) for v in box), state or "ignored", index))
                pixels[f"{stem}.jpg"] = image
    return cases, pixels


def relit_labels(data_root: str | Path, towns: Sequence[str]) -> tuple[list[LabelCase], dict[str, object]]:
    """Every red and green head of ``towns`` that :func:`relight.relight_boxes` relights as amber, in the
    frames' relit pixels (BGR) by name."""
    cases, pixels = light_labels(data_root, towns)
    by_frame: dict[str, list[LabelCase]] = {}
    for c in cases:
        if c.state in relight.SOURCE_HUES:
            by_frame.setdefault(c.image, []).append(c)
    out, relit_pixels = [], {}
    for name, heads in sorted(by_frame.items()):
        image, boxes = relight.relight_boxes(pixels[name], [(c.state, tuple(int(v) for v in c.box)) for c in heads],
                                             np.random.default_rng(0), 1.0)
        out += [LabelCase(name, c.box, RELIT, c.index) for c, (state, _) in zip(heads, boxes) if state == "yellow"]
        relit_pixels[name] = image
    return out, relit_pixels


def write_label_sheets(out_dir: Path, data_root: str | Path, towns: Sequence[str], relit: bool = False
                       ) -> dict[str, object]:
    cases, pixels = (relit_labels if relit else light_labels)(data_root, towns)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, object] = {"towns": list(towns), "counts": {}, "sheets": []}
    for group in ((RELIT,) if relit else GROUPS):
        chosen = sorted((c for c in cases if c.state == group), key=lambda c: -c.height_px)
        summary["counts"][group] = len(chosen)
        pages = -(-len(chosen) // PER_PAGE)
        for page, start in enumerate(range(0, len(chosen), PER_PAGE)):
            path = out_dir / f"labels_{group}_{page + 1}.png"
            title = f"{'+'.join(towns)}: {group} labels, page {page + 1} of {pages}"
            cv2.imwrite(str(path), render_sheet(chosen[start:start + PER_PAGE], pixels, title, limit=PER_PAGE))
            summary["sheets"].append(str(path))
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tls_assist.training label-sheets",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("out_dir", type=Path)
    ap.add_argument("--data-root", default=None, help="the data packs (default: $TLS_ASSIST_DATA or shared/data)")
    ap.add_argument("--towns", nargs="+", default=["Town01", "Town03", "Town04"])
    ap.add_argument("--relit", action="store_true", help="the red and green heads relit as amber instead")
    a = ap.parse_args(argv)
    data_root = a.data_root or default_data_root()
    towns = sorted({stem.split("_")[0] for stem in list_carla(data_root)})
    if not towns:
        raise InputError(f"no CARLA frames in {Path(data_root) / 'carla_od' / 'images'}: point --data-root (or "
                         "$TLS_ASSIST_DATA) at the data packs")
    unknown = [t for t in a.towns if t not in towns]
    if unknown:
        raise InputError(f"--towns {' '.join(unknown)}: no frames of {'it' if len(unknown) == 1 else 'them'}; the "
                         f"data root has {', '.join(towns)}")
    refuse_overwriting({"out_dir": str(a.out_dir)}, [("the data root", data_root)])
    check_output_folder("out_dir", a.out_dir)
    print(json.dumps(write_label_sheets(a.out_dir, data_root, a.towns, a.relit), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
