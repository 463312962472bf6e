"""State validation: the paper's recency- and criticality-weighted buffer over the last N frames.

W(c) = sum_{k=0}^{N-1} (N - k) * S(c) * [f_{n-k} = c], and the validated state is argmax_c W(c).

Two cases the paper leaves open, decided here:
- Before the buffer is full (the first N-1 frames of a route) the missing past frames count as ``none``
  observations, which carry S = 0; so a red seen on the very first frame is reported at once.
- Candidates are the states present in the buffer. Exact ties between them are broken by the safety priority
  (red > yellow > green > off > none). This also decides the all-zero case: a buffer of ``off`` and ``none``
  (both S = 0) reports ``off`` while an ``off`` observation is in the buffer.
"""

from __future__ import annotations

from collections import deque
from typing import Mapping, Sequence

from tls_assist.types import NONE


class StateValidator:
    """Keeps the last ``buffer_size`` raw states of one route; ``reset()`` at the start of a new route."""

    def __init__(self, buffer_size: int, state_weights: Mapping[str, float], priority: Sequence[str]) -> None:
        self.buffer_size = buffer_size
        self.state_weights = dict(state_weights)
        self._rank = {state: i for i, state in enumerate([*priority, NONE])}
        self._history: deque[str] = deque(maxlen=buffer_size)

    def reset(self) -> None:
        self._history.clear()

    @property
    def history(self) -> tuple[str, ...]:
        """Raw states in the buffer, newest first."""
        return tuple(reversed(self._history))

    def scores(self) -> dict[str, float]:
        """W(c) for each state present in the buffer."""
        n = self.buffer_size
        scores: dict[str, float] = {}
        for k, state in enumerate(self.history):
            scores[state] = scores.get(state, 0.0) + (n - k) * self.state_weights.get(state, 0.0)
        return scores

    def update(self, raw_state: str) -> tuple[str, str]:
        """Add this frame's raw state; return (validated state, reason)."""
        self._history.append(raw_state)
        scores = self.scores()
        state = min(scores, key=lambda s: (-scores[s], self._rank.get(s, len(self._rank))))
        shown = ", ".join(f"{s}={w:g}" for s, w in sorted(scores.items(), key=lambda kv: self._rank.get(kv[0], 99)))
        return state, f"buffer {list(self.history)} scores {shown} -> {state}"
