"""Relevance prediction: which of the light states seen in one frame the agent should act on."""

from __future__ import annotations

from collections import Counter
from typing import Sequence

from tls_assist.types import NONE, Detection


def predict_relevant_state(
    lights: Sequence[Detection], priority: Sequence[str], use_majority: bool = True
) -> tuple[str, tuple[Detection, ...], str]:
    """Return (state, the detections that decided it, the reason in words).

    With ``use_majority`` (the paper's rule) the state with the most detections wins; when several states tie for
    the most, the first of them in ``priority`` (red > yellow > green > off) wins, because missing a red costs more
    than an extra stop. Without it (the paper's "detection only" ablation) the single most confident light wins.
    """
    if not lights:
        return NONE, (), "no traffic light detected"
    if not use_majority:
        best = max(lights, key=lambda d: d.conf)
        return best.cls, (best,), f"most confident light: {best.cls} ({best.conf:.2f})"
    counts = Counter(d.cls for d in lights)
    top = max(counts.values())
    leaders = [state for state in priority if counts.get(state) == top]
    state = leaders[0]
    votes = ", ".join(f"{s}={counts[s]}" for s in priority if s in counts)
    if len(leaders) == 1:
        reason = f"majority of {len(lights)} lights ({votes})"
    else:
        reason = f"no clear majority ({votes}); priority picks {state}"
    return state, tuple(d for d in lights if d.cls == state), reason
