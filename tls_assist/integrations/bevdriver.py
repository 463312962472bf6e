"""BEVDriver: its model has no notice path, so the message is appended to the text input.

BEVDriver's ``run_step`` builds ``input_data['text_input'] = [self.curr_instruction]`` and calls
``self.net(input_data, ...)``. ``curr_instruction`` must not change (a change clears the visual history), so
``TextInputInjector`` wraps ``agent.net``: on each model call it appends the current message to the texts of
``text_input`` in that call's own dict, and hands everything else through to the real model.

The LLM tokenizer keeps ``max_txt_len`` (64) tokens and truncates on the LEFT, so a long message would cut the
navigation instruction. ``compose_text`` keeps instruction + message within the budget: it tries the whole
message, then its shorter alternatives (``Notice.parts``: the bank's shortest wording of both, the light
sentence, the sign sentence ...), and appends nothing when none fits; the instruction itself is never
shortened. Tokens are counted

- with the model's own tokenizer when one is injected (``install`` takes ``agent.net.llm_tokenizer`` when the
  model has one: exact, including its BOS/EOS tokens), else
- with ``byte_bound``: UTF-8 bytes + 1 + ``special_tokens`` (2). Every token of a byte-level BPE or a
  SentencePiece model with byte fallback (LLaMA/Vicuna) covers at least one byte, and SentencePiece adds one
  word-boundary prefix, so this never under-counts, whatever the tokenizer (it over-counts by about 4x for
  English, i.e. it is safe but leaves room for fewer words).

Python 3.7 syntax, standard library only.
"""

import logging

LOG = logging.getLogger("tls_assist.integrations.bevdriver")
DEFAULT_MAX_TOKENS = 64
HOOK = "bevdriver"


def byte_bound(text, special_tokens=2):
    """An upper bound on the token count of ``text`` for any byte-level/byte-fallback tokenizer."""
    return len(text.encode("utf-8")) + 1 + special_tokens


def tokenizer_counter(tokenizer):
    """A token counter from a Hugging Face tokenizer (``tokenizer(text)["input_ids"]``, special tokens included),
    an object with ``encode(text)``, or a function returning the ids or their number."""
    def count(text):
        if callable(tokenizer):
            out = tokenizer(text)
            if isinstance(out, int):
                return out
            ids = out.get("input_ids") if hasattr(out, "get") else getattr(out, "input_ids", out)
        else:
            ids = tokenizer.encode(text)
        if len(ids) and isinstance(ids[0], (list, tuple)):
            ids = ids[0]
        return len(ids)
    return count


def compose_text(instruction, candidates, max_tokens=DEFAULT_MAX_TOKENS, count=byte_bound, separator=" "):
    """(text, appended): ``instruction`` plus the first candidate that keeps the whole within ``max_tokens``;
    ``appended`` is '' when nothing fits (or nothing was offered). The instruction is never cut."""
    seen = []
    for candidate in candidates:
        candidate = (candidate or "").strip()
        if candidate and candidate not in seen:
            seen.append(candidate)
    if not seen:
        return instruction, ""
    for candidate in seen:
        text = (instruction + separator + candidate) if instruction else candidate
        if count(text) <= max_tokens:
            return text, candidate
    return instruction, ""


class TextInputInjector(object):
    """A stand-in for BEVDriver's ``net``: calls append ``provider()``'s message to ``input_data['text_input']``;
    every attribute (``visual_encoder``, ``eval``, ``max_txt_len`` ...) is the real model's."""

    def __init__(self, net, provider, max_tokens=DEFAULT_MAX_TOKENS, count=byte_bound, counter_name="byte bound"):
        object.__setattr__(self, "_tls_net", net)
        object.__setattr__(self, "_tls_provider", provider)
        object.__setattr__(self, "_tls_max_tokens", int(max_tokens))
        object.__setattr__(self, "_tls_count", count)
        object.__setattr__(self, "_tls_counter_name", counter_name)
        object.__setattr__(self, "_tls_stats", {"calls": 0, "appended": 0, "no_room": 0, "errors": 0})
        object.__setattr__(self, "_tls_logged", set())
        object.__setattr__(self, "last_text", None)

    def _tls_inject(self, input_data):
        notice = self._tls_provider()
        if notice is None or not getattr(notice, "message", ""):
            return
        texts = input_data.get("text_input")
        if not isinstance(texts, list):
            return
        candidates = [notice.message] + list(getattr(notice, "parts", ()))
        out = []
        for text in texts:
            composed, appended = compose_text(str(text), candidates, self._tls_max_tokens, self._tls_count)
            out.append(composed)
            if appended:
                self._tls_stats["appended"] += 1
            else:
                self._tls_stats["no_room"] += 1
                self._tls_once("no_room", "a tls-assist message did not fit the %d-token budget (%s) next to "
                                          "the instruction %r; left out (logged once)"
                               % (self._tls_max_tokens, self._tls_counter_name, text))
        input_data["text_input"] = out
        object.__setattr__(self, "last_text", out[0] if out else None)

    def _tls_once(self, kind, text):
        if kind not in self._tls_logged:
            self._tls_logged.add(kind)
            LOG.warning(text)

    def __call__(self, input_data, *args, **kwargs):
        self._tls_stats["calls"] += 1
        try:
            if isinstance(input_data, dict):
                self._tls_inject(input_data)
        except Exception as exc:  # the model call must happen whatever goes wrong here
            self._tls_stats["errors"] += 1
            self._tls_once("error", "tls-assist text injection failed (%s: %s); the model gets the plain "
                                    "instruction (logged once)" % (type(exc).__name__, exc))
        return self._tls_net(input_data, *args, **kwargs)

    def __getattr__(self, name):
        return getattr(object.__getattribute__(self, "_tls_net"), name)

    def __setattr__(self, name, value):
        setattr(self._tls_net, name, value)

    @property
    def tls_assist_stats(self):
        return dict(self._tls_stats)


def token_budget(agent, max_tokens=0, tokenizer=None):
    """(max_tokens, count, counter name) for ``agent``: an explicit budget, else the model's ``max_txt_len``,
    else 64; the injected tokenizer, else the model's ``llm_tokenizer``, else the byte bound."""
    net = getattr(agent, "net", None)
    if not max_tokens:
        max_tokens = getattr(net, "max_txt_len", None) or DEFAULT_MAX_TOKENS
    tokenizer = tokenizer if tokenizer is not None else getattr(net, "llm_tokenizer", None)
    if tokenizer is not None:
        return int(max_tokens), tokenizer_counter(tokenizer), "the model's tokenizer"
    return int(max_tokens), byte_bound, "byte bound"


def install(agent, provider, max_tokens=0, tokenizer=None):
    """Wrap ``agent.net`` so each model call gets ``provider()``'s Notice appended to its text input. Returns
    the injector (its ``tls_assist_stats`` count appended / no-room calls)."""
    net = getattr(agent, "net", None)
    if net is None:
        raise AttributeError("agent has no 'net' (the BEVDriver model) to wrap; install after setup()")
    if isinstance(net, TextInputInjector):
        return net
    budget, count, name = token_budget(agent, max_tokens, tokenizer)
    injector = TextInputInjector(net, provider, budget, count, name)
    agent.net = injector
    LOG.info("tls-assist appends messages to BEVDriver's text input within %d tokens (counted with %s)",
             budget, name)
    return injector


def attach(agent, settings=None, engine=None, detectors=None):
    """The whole BEVDriver integration on a constructed agent, without the wrapper agent: its planner's
    ``traffic_notice(tick_data)`` runs the pipeline on the RGB views of ``tick_data`` (once per model tick, like
    LMDrive's notices) and the model's text input gets the result. Returns (LMDriveNotice, injector)."""
    from tls_assist.integrations.lmdrive import LMDriveNotice, patch_traffic_notice
    from tls_assist.integrations.settings import Settings

    settings = settings or Settings.resolve()
    notice = LMDriveNotice(settings, engine=engine, detectors=detectors)
    if notice.engine is None:  # off / gt: BEVDriver's model ignores notices, nothing to change
        return notice, None

    def provider(tick_data, original):
        return notice.traffic_notice(tick_data)

    patch_traffic_notice(agent, provider)
    injector = install(agent, lambda: notice.engine.current, settings.max_tokens)
    return notice, injector
