"""Traffic-sign decision stages: filtering (size, duplicates) and prioritisation."""

from tls_assist.signs.filtering import filter_signs
from tls_assist.signs.priority import prioritise_signs

__all__ = ["filter_signs", "prioritise_signs"]
