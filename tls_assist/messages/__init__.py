"""Message generation: validated light state + prioritised sign -> one short notice for the agent."""

from tls_assist.messages.generator import MessageGenerator
from tls_assist.messages.phrases import PHRASE_BANKS

__all__ = ["MessageGenerator", "PHRASE_BANKS"]
