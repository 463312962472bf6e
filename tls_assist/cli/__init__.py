"""The ``tls-assist`` command line."""
