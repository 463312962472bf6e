"""The core side of the integrations (Python 3.11, tls-assist installed): a pipeline per ablation mode, and the
notice record both the in-process backend and ``tls-assist serve`` hand to the adapters.

Everything an adapter gets back is a plain dict (the service's JSON reply), built by ``notice_record``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from tls_assist.config import PipelineConfig, load_config
from tls_assist.errors import ConfigError
from tls_assist.integrations.settings import MODES, PASSIVE_MODES
from tls_assist.messages.phrases import PHRASE_BANKS
from tls_assist.pipeline import Pipeline
from tls_assist.types import FrameResult, NONE


def mode_overrides(mode: str) -> dict[str, Any]:
    if mode not in MODES:
        raise ConfigError(f"unknown TLS-Assist mode {mode!r}; expected one of {', '.join(MODES)}")
    if mode in PASSIVE_MODES:
        raise ConfigError(f"mode {mode!r} runs no pipeline; nothing to build")
    return dict(MODES[mode][0])


def build_config(mode: str = "tls", overrides: Mapping[str, Any] | None = None, config_path: str | Path | None = None,
                 colour_order: str = "rgb") -> PipelineConfig:
    """The YAML file (if any), then the mode's overrides, then ``overrides``; the colour order is the adapter's
    (it knows what its frames are), whatever the file says."""
    merged = mode_overrides(mode)
    merged.update(overrides or {})
    merged["preprocessing.colour_order"] = colour_order
    return load_config(config_path or None, merged)


def build_pipeline(mode: str = "tls", overrides: Mapping[str, Any] | None = None,
                   config_path: str | Path | None = None, colour_order: str = "rgb",
                   detectors: Mapping[str, Any] | None = None) -> Pipeline:
    pipeline = Pipeline(build_config(mode, overrides, config_path, colour_order), detectors=detectors)
    pipeline.warm_up(detectors=detectors is None)  # injected detectors are the caller's to warm
    return pipeline


def message_parts(result: FrameResult, config: PipelineConfig) -> list[str]:
    """Shorter alternatives of the message, best first, for an adapter short of space (BEVDriver's token
    budget): the bank's shortest wording of both parts, then the light sentence, its shortest wording, the sign
    sentence and its shortest wording. Empty when there is no message."""
    if not result.message:
        return []
    bank = PHRASE_BANKS.get(config.messages.phrases, {})
    light_part, sign_part = result.light_message, result.sign_message

    def shortest(table: str, cls: str, fallback: str) -> str:
        options = bank.get(table, {}).get(cls, []) if cls != NONE else []
        return min(options, key=len) if options and fallback else fallback

    short_light = shortest("lights", result.light, light_part)
    short_sign = shortest("signs", result.sign, sign_part)
    both = config.messages.separator.join((short_light, short_sign)) if light_part and sign_part else ""
    out: list[str] = []
    for candidate in (both, light_part, short_light, sign_part, short_sign):
        if candidate and candidate != result.message and candidate not in out:
            out.append(candidate)
    return out


def rig_record(config: PipelineConfig) -> dict[str, dict[str, float]]:
    """The camera rig the pipeline expects, per view: yaw, fov, width, height."""
    rig = config.preprocessing.rig
    return {name: {"yaw": cam.yaw_deg, "fov": cam.fov_deg, "width": cam.width, "height": cam.height}
            for name, cam in (("front", rig.front), ("left", rig.left), ("right", rig.right))}


def notice_record(result: FrameResult, config: PipelineConfig) -> dict[str, Any]:
    """What an adapter needs from one FrameResult (JSON-ready)."""
    record: dict[str, Any] = {
        "frame": result.frame,
        "message": result.message,
        "light": result.light,
        "light_raw": result.light_raw,
        "sign": result.sign,
        "parts": message_parts(result, config),
        "view": result.view,
        # why a frame was not stitched or was brightened: a fallback is otherwise unexplained to a remote agent
        "reasons": [r for r in result.reasons if r.startswith("preprocessing:")],
        "timings_ms": {k: round(v, 3) for k, v in result.timings_ms.items()},
        "error": result.error,
    }
    return record
