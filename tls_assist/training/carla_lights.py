"""CARLA traffic-light heads the data pack does not box, found by eye (``carla_light_gaps.json``).

The pack's boxes come from semantic segmentation and miss some heads. An unboxed head is a background pixel to
the builder: a negative in the training tiles that teaches the detector to pass real heads by, and a false alarm
in the held-out town when a detector finds it. The file lists the heads found by eye among the detectors'
unmatched proposals (its ``how`` says how; 28 of 55 candidates); ``DatasetConfig.unboxed_heads`` adds them to
the pack's boxes, as if they were lines of the frames' label files, so they get a state from the lamp-colour
rule or are masked like any other box.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

GAPS_FILE = Path(__file__).with_name("carla_light_gaps.json")
HEAD_KINDS = ("certain", "uncertain")


@lru_cache(maxsize=4)
def unboxed_heads(path: Path = GAPS_FILE) -> dict[str, tuple[tuple[tuple[int, int, int, int], bool], ...]]:
    """``{image stem: ((box x1 y1 x2 y2, certain), ...)}`` of the heads the pack does not box; an uncertain one
    (perhaps a head) is to be masked whatever its lamp shows."""
    doc = json.loads(Path(path).read_text())
    out = {}
    for stem, entries in doc["boxes"].items():
        heads = []
        for entry in entries:
            x1, y1, x2, y2 = (int(v) for v in entry["box"])
            if entry["head"] not in HEAD_KINDS:
                raise ValueError(f"{Path(path).name}: {stem}: head {entry['head']!r} is not one of "
                                 f"{', '.join(HEAD_KINDS)}")
            if x2 <= x1 or y2 <= y1:
                raise ValueError(f"{Path(path).name}: {stem}: box {entry['box']} needs x1 < x2 and y1 < y2")
            heads.append(((x1, y1, x2, y2), entry["head"] == "certain"))
        out[stem] = tuple(heads)
    return out
