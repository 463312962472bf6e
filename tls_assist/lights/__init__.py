"""Traffic-light decision stages: relevance prediction (one frame) and state validation (over time)."""

from tls_assist.lights.relevance import predict_relevant_state
from tls_assist.lights.validation import StateValidator

__all__ = ["predict_relevant_state", "StateValidator"]
