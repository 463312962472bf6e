"""Every integration test starts with no TLS_ASSIST_* variable set (the switches are read from the environment)."""

import os

import pytest


@pytest.fixture(autouse=True)
def _clean_tls_assist_environment(monkeypatch):
    for name in list(os.environ):
        if name.startswith("TLS_ASSIST_"):
            monkeypatch.delenv(name, raising=False)
