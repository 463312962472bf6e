"""Where each agent's notices come from; the driver and controller are the same for all of them.

- ``no-notice``: no notices (the baseline that misses lights and signs);
- ``tls-assist``: the pipeline's message on the ego's own camera frame, each tick;
- ``oracle``: the message the pipeline's generator would give for the simulator's ground truth, with LMDrive's
  planner rule for lights (the light of the ego's lane whose stop line is within ``LIGHT_RANGE_M``) and the same
  range for signs ahead on the route;
- ablations of tls-assist: ``D`` (detection only: no relevance prediction, no state validation), ``D+RP``,
  ``D+SV``, ``TLR-only`` (signs off), ``TSR-only`` (lights off).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np

from tls_assist.config import SHIPPED, MessagesConfig
from tls_assist.messages import MessageGenerator
from tls_assist.types import NONE

LIGHT_RANGE_M = 40.0
SIGN_RANGE_M = 40.0

#: agent name -> pipeline overrides (None: not a pipeline agent)
PIPELINE_AGENTS: dict[str, dict[str, Any]] = {
    "tls-assist": {},
    "D": {"lights.relevance": False, "lights.validation": False},
    "D+RP": {"lights.validation": False},
    "D+SV": {"lights.relevance": False},
    "TLR-only": {"signs.enabled": False},
    "TSR-only": {"lights.enabled": False},
}
AGENTS: tuple[str, ...] = ("no-notice", "tls-assist", "oracle", *[a for a in PIPELINE_AGENTS if a != "tls-assist"])


class NoticeSource(Protocol):
    needs_camera: bool

    def reset(self) -> None: ...

    def notice(self, world: Any, frame: np.ndarray | None, s: float) -> str: ...


class NoNotice:
    needs_camera = False
    last: Any = None

    def reset(self) -> None:
        pass

    def notice(self, world: Any, frame: np.ndarray | None, s: float) -> str:
        return ""


def ground_truth(world: Any, s: float) -> tuple[str, str]:
    """(light state, sign class) the oracle reports at route position ``s`` (NONE when nothing in range)."""
    light = NONE
    best = None
    for placed in world.lights:
        d = placed.stop.s - s
        if -1.0 <= d <= LIGHT_RANGE_M and (best is None or d < best):
            best, light = d, placed.state if placed.state in ("red", "yellow", "green") else NONE
    sign = NONE
    best = None
    for placed in world.signs:
        d = placed.s - s
        if -1.0 <= d <= SIGN_RANGE_M and (best is None or d < best):
            best, sign = d, placed.spec.kind
    return light, sign


class Oracle:
    needs_camera = False

    def __init__(self, messages: MessagesConfig | None = None) -> None:
        self.generator = MessageGenerator(messages or MessagesConfig())
        self.last: Any = None

    def reset(self) -> None:
        self.generator.reset()

    def notice(self, world: Any, frame: np.ndarray | None, s: float) -> str:
        light, sign = ground_truth(world, s)
        self.last = (light, sign)
        return self.generator.compose(light, sign)


class PipelineNotice:
    needs_camera = True

    def __init__(self, overrides: dict[str, Any], model: str | None = None, config: str | None = None,
                 extra: dict[str, Any] | None = None) -> None:
        from tls_assist.pipeline import Pipeline

        model = model or SHIPPED
        if model != SHIPPED and not Path(model).exists():
            raise FileNotFoundError(f"detector model {model} not found; pass --model FILE (an ONNX detector)")
        merged = {"detection.light_model": model, "detection.sign_model": model, **(extra or {}), **overrides}
        self.pipeline = Pipeline.from_config(config, **merged)
        self.last: Any = None

    def reset(self) -> None:
        self.pipeline.reset()

    def notice(self, world: Any, frame: np.ndarray | None, s: float) -> str:
        if frame is None:
            return ""
        left, right = world.side_frames() if hasattr(world, "side_frames") else (None, None)
        self.last = self.pipeline.step(frame, left, right)
        return self.last.message if self.last.error is None else ""


def make_source(agent: str, model: str | None = None, config: str | None = None,
                extra: dict[str, Any] | None = None) -> NoticeSource:
    if agent == "no-notice":
        return NoNotice()
    if agent == "oracle":
        return Oracle()
    if agent in PIPELINE_AGENTS:
        return PipelineNotice(PIPELINE_AGENTS[agent], model, config, extra)
    raise KeyError(f"unknown agent {agent!r}; known: {', '.join(AGENTS)}")
