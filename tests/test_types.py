"""The class families: which classes, and which generic dataset labels, belong to lights and to signs."""

import pytest

from tls_assist.types import ALL_CLASSES, GENERIC_CLASSES, LIGHT_STATES, SIGN_CLASSES, family


@pytest.mark.parametrize("cls, expected", [
    *[(c, "lights") for c in LIGHT_STATES],
    *[(c, "signs") for c in SIGN_CLASSES],
    ("traffic_light", "lights"),  # generic labels (the CARLA pack's) go with their family
    ("traffic_sign", "signs"),
])
def test_family(cls, expected):
    assert family(cls) == expected


def test_generic_labels_cover_each_family_once():
    assert sorted(m for members in GENERIC_CLASSES.values() for m in members) == sorted(ALL_CLASSES)
    assert not set(GENERIC_CLASSES) & set(ALL_CLASSES)
