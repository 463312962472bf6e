"""CARLA traffic-light heads the data pack does not box, found by eye (``carla_light_gaps.json``).

The pack's boxes come from semantic segmentation and miss some heads. An unboxed head is a background pixel to
the builder: a negative in the training tiles that teaches the detector to pass real heads by, and a false alarm
in the held-out town when a detector finds it. The file lists the heads found by eye among the detectors'
unmatched proposals, in search rounds (its ``rounds`` say how each looked: round 1 the frames as they are, 28 of
55 candidates; round 2 the frames enlarged 1.6x, 13 of 90 more). ``DatasetConfig.unboxed_heads`` = N adds the
heads of rounds 1 to N to the pack's boxes, as if they were lines of the frames' label files, so they get a state
from the lamp-colour rule or are masked like any other box; a build keeps its labels when a later round is
added to the file.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

GAPS_FILE = Path(__file__).with_name("carla_light_gaps.json")
HEAD_KINDS = ("certain", "uncertain")

Heads = dict[str, tuple[tuple[tuple[int, int, int, int], bool], ...]]


@lru_cache(maxsize=4)
def _read(path: Path) -> tuple[int, dict[str, tuple[tuple[tuple[int, int, int, int], bool, int], ...]]]:
    """(last round, ``{image stem: ((box, certain, round), ...)}``), every entry checked."""
    name = Path(path).name
    doc = json.loads(Path(path).read_text())
    rounds = [r["round"] for r in doc.get("rounds", ())]
    if rounds != list(range(1, len(rounds) + 1)):
        raise ValueError(f"{name}: rounds {rounds} must be numbered 1, 2, ... in order")
    out = {}
    for stem, entries in doc["boxes"].items():
        heads = []
        for entry in entries:
            x1, y1, x2, y2 = (int(v) for v in entry["box"])
            if entry["head"] not in HEAD_KINDS:
                raise ValueError(f"{name}: {stem}: head {entry['head']!r} is not one of {', '.join(HEAD_KINDS)}")
            if x2 <= x1 or y2 <= y1:
                raise ValueError(f"{name}: {stem}: box {entry['box']} needs x1 < x2 and y1 < y2")
            if entry.get("round") not in rounds:
                raise ValueError(f"{name}: {stem}: round {entry.get('round')!r} is not one of the file's rounds "
                                 f"{rounds}")
            heads.append(((x1, y1, x2, y2), entry["head"] == "certain", entry["round"]))
        out[stem] = tuple(heads)
    return len(rounds), out


def last_round(path: Path = GAPS_FILE) -> int:
    """The number of search rounds the file holds: ``unboxed_heads`` may be 0 (none) up to it."""
    return _read(path)[0]


@lru_cache(maxsize=8)
def unboxed_heads(rounds: int | None = None, path: Path = GAPS_FILE) -> Heads:
    """``{image stem: ((box x1 y1 x2 y2, certain), ...)}`` of the heads the pack does not box that search rounds 1
    to ``rounds`` found (all of them with None); an uncertain one (perhaps a head) is to be masked whatever its
    lamp shows."""
    last, found = _read(path)
    upto = last if rounds is None else rounds
    out = {}
    for stem, heads in found.items():
        kept = tuple((box, certain) for box, certain, r in heads if r <= upto)
        if kept:
            out[stem] = kept
    return out
