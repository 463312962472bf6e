"""tls-assist: camera-based traffic light and sign assistance for language-driven driving agents.

    from tls_assist import Pipeline
    pipeline = Pipeline.from_config()           # or Pipeline.from_config("my.yaml", **{"lights.relevance": False})
    result = pipeline.step(front_rgb)           # or pipeline.step(front, left, right) for the three-view rig
    result.message, result.light, result.sign, result.reasons
    pipeline.reset()                            # at the start of each route
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# Names resolved on first use, so that importing one stage (or the training tools) does not load them all.
_EXPORTS = {
    "Pipeline": "tls_assist.pipeline",
    "PipelineConfig": "tls_assist.config",
    "load_config": "tls_assist.config",
    "Detection": "tls_assist.types",
    "FrameResult": "tls_assist.types",
    "TlsAssistError": "tls_assist.errors",
    "InputError": "tls_assist.errors",
    "ConfigError": "tls_assist.errors",
    "ModelError": "tls_assist.errors",
}

__all__ = [*_EXPORTS, "__version__"]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'tls_assist' has no attribute {name!r}")
