"""Sign filtering: drop signs too far away to act on, and keep one detection per physical sign."""

from __future__ import annotations

from typing import Sequence

from tls_assist.types import Detection, iou


def filter_signs(
    signs: Sequence[Detection], min_height_px: float, duplicate_iou: float
) -> tuple[tuple[Detection, ...], list[str]]:
    """Return (kept signs, most confident first; reasons for every sign dropped).

    A duplicate is a box of the same class that overlaps a more confident kept box by more than
    ``duplicate_iou``: detectors often fire twice on one sign (e.g. on its face and its plate).
    """
    reasons: list[str] = []
    kept: list[Detection] = []
    for sign in sorted(signs, key=lambda d: d.conf, reverse=True):
        if sign.height < min_height_px:
            reasons.append(f"dropped {sign.cls} ({sign.height:.0f} px < {min_height_px:g} px tall)")
            continue
        twin = next((k for k in kept if k.cls == sign.cls and iou(k.box, sign.box) > duplicate_iou), None)
        if twin is not None:
            reasons.append(f"dropped duplicate {sign.cls} ({sign.conf:.2f}, IoU {iou(twin.box, sign.box):.2f})")
            continue
        kept.append(sign)
    return tuple(kept), reasons
