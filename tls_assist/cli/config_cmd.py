"""``tls-assist config``: the default config as commented YAML, or the parameter table as Markdown."""

from __future__ import annotations

import argparse
from typing import Sequence

from tls_assist.config import default_yaml, parameter_table


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="tls-assist config", description=__doc__)
    fmt = parser.add_mutually_exclusive_group()
    fmt.add_argument("--yaml", action="store_true", help="the commented default config (the default output)")
    fmt.add_argument("--markdown", action="store_true", help="the parameter table of the README")
    args = parser.parse_args(argv)
    print(parameter_table() if args.markdown else default_yaml(), end="")
    return 0
