"""``KEY=VALUE`` settings of the training command line (``--dataset-set``, ``--train-set``)."""

from __future__ import annotations

from typing import Any, Collection, Sequence


def parse_settings(items: Sequence[str], known: Collection[str], what: str) -> dict[str, Any]:
    """``KEY=VALUE`` items as a dict, each value read as YAML (lists become tuples). A key not in ``known`` or an
    unreadable value raises ``ValueError`` naming the item and ``what`` it sets."""
    import yaml

    values: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or key not in known:
            raise ValueError(f"{what} setting {item!r}: expected KEY=VALUE with {_keys_hint(key, known)}")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise ValueError(f"{what} setting {item!r}: {raw!r} is not a YAML value") from None
        values[key] = tuple(value) if isinstance(value, list) else value
    return values


def _keys_hint(key: str, known: Collection[str]) -> str:
    """The keys to name in an error: all of a short list, else those closest to ``key``."""
    if len(known) <= 40:
        return f"KEY one of {sorted(known)}"
    import difflib

    close = difflib.get_close_matches(key, sorted(known), n=5, cutoff=0.5)
    return f"KEY one of {len(known)} names" + (f"; closest to {key!r}: {', '.join(close)}" if close else "")
