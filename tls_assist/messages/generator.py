"""Turn a light state and a sign class into the notice text: light message + sign message."""

from __future__ import annotations

import random

from tls_assist.config import MessagesConfig
from tls_assist.errors import ConfigError
from tls_assist.messages.phrases import PHRASE_BANKS


class MessageGenerator:
    def __init__(self, config: MessagesConfig) -> None:
        if config.phrases not in PHRASE_BANKS:
            raise ConfigError(f"messages.phrases must be one of {', '.join(PHRASE_BANKS)}, got {config.phrases!r}")
        self.bank = PHRASE_BANKS[config.phrases]
        self.config = config
        self._rng = random.Random(config.seed)

    def reset(self) -> None:
        self._rng = random.Random(self.config.seed)

    def _phrase(self, table: str, cls: str) -> str:
        options = self.bank[table].get(cls, [])
        if not options:
            return ""
        if self.config.paraphrase == "random":
            return self._rng.choice(options)
        return options[0]

    def light_message(self, state: str) -> str:
        return self._phrase("lights", state)

    def sign_message(self, sign: str) -> str:
        return self._phrase("signs", sign)

    def compose_parts(self, light_state: str, sign: str) -> tuple[str, str, str]:
        """(light message, sign message, the notice = both joined); empty strings where nothing is to be said."""
        light, sign_text = self.light_message(light_state), self.sign_message(sign)
        return light, sign_text, self.config.separator.join(p for p in (light, sign_text) if p)

    def compose(self, light_state: str, sign: str) -> str:
        """The notice; an empty string when neither part has anything to say."""
        return self.compose_parts(light_state, sign)[2]
