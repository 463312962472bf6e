"""Plugging a language-model driver into the loop: :class:`PromptDriver` asks any ``ask(prompt) -> reply``
callable (a local model, an API client, a test double) what to do each tick and turns the reply into the same
:class:`~tls_assist.sim.driver.DriverCommand` the rule driver gives.

The prompt carries what LMDrive's model would get as text (the notice) plus the ego's speed and the distance to
the next stop line; the reply must contain ``STOP`` or ``GO <km/h>`` (anything else: keep the last command).
``every`` asks only every n-th tick (a model at 2 Hz in a 10 Hz loop) and holds the command in between.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Callable

from tls_assist.sim.driver import KMH, DriverCommand, DriverInput

PROMPT = ("You are driving a car. Speed: {speed:.0f} km/h. Next stop line: {line}. Notice: \"{notice}\".\n"
          "Reply with exactly one of: STOP (stop at the stop line) | GO <speed in km/h>.")
_GO = re.compile(r"\bGO\s+(\d+(?:\.\d+)?)", re.I)
_STOP = re.compile(r"\bSTOP\b", re.I)


@dataclass
class PromptDriver:
    ask: Callable[[str], str]
    every: int = 1
    default_kmh: float = 50.0
    template: str = PROMPT
    prompts: list[str] = field(default_factory=list)  # the last few prompts, for inspection
    _n: int = 0
    _last: DriverCommand | None = None

    def reset(self) -> None:
        self._n, self._last = 0, None
        self.prompts.clear()

    def act(self, inp: DriverInput) -> DriverCommand:
        if self._last is not None and self._n % self.every:
            self._n += 1
            return self._last_for(inp)
        self._n += 1
        line = "none ahead" if inp.stop_line_distance is None else f"{inp.stop_line_distance:.0f} m ahead"
        prompt = self.template.format(speed=inp.speed * 3.6, line=line, notice=inp.notice or "none")
        self.prompts[:] = (self.prompts + [prompt])[-5:]
        reply = self.ask(prompt) or ""
        if _STOP.search(reply):
            self._last = DriverCommand(self.default_kmh * KMH, inp.stop_line_distance,
                                       f"model: {reply.strip()[:40]}")
        elif (m := _GO.search(reply)) is not None:
            self._last = DriverCommand(float(m.group(1)) * KMH, None, f"model: {reply.strip()[:40]}")
        elif self._last is None:
            self._last = DriverCommand(self.default_kmh * KMH, None, "model reply not understood; cruising")
        return self._last_for(inp)

    def _last_for(self, inp: DriverInput) -> DriverCommand:
        """A held STOP keeps pointing at the (moving) stop line."""
        cmd = self._last
        if cmd is not None and cmd.stop_distance is not None:
            return DriverCommand(cmd.target_speed, inp.stop_line_distance, cmd.reason)
        return cmd
