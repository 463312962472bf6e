"""Errors a user can cause, each with a message that says what is wrong and what to do."""


class TlsAssistError(Exception):
    """Base class: the CLI prints these as one line instead of a traceback."""


class InputError(TlsAssistError):
    """A frame, view or record that cannot be used (corrupt, wrong shape, wrong schema)."""


class ConfigError(TlsAssistError):
    """A configuration file or value that is malformed or out of range."""


class ModelError(TlsAssistError):
    """A detector model that is missing, unreadable or of the wrong shape."""
