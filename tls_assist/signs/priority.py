"""Sign prioritisation: one sign per frame, the most safety-critical first (stop > yield > 30 > 60 > 90)."""

from __future__ import annotations

from typing import Sequence

from tls_assist.types import NONE, Detection


def prioritise_signs(signs: Sequence[Detection], priority: Sequence[str]) -> tuple[str, str]:
    """Return (the sign class to report or ``none``, the reason)."""
    present = {d.cls for d in signs}
    for cls in priority:
        if cls in present:
            others = sorted(present - {cls}, key=list(priority).index)
            return cls, f"{cls} outranks {', '.join(others)}" if others else f"only sign: {cls}"
    return NONE, "no traffic sign kept"
