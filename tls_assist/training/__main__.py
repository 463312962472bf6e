"""``python -m tls_assist.training {train,dataset,label-sheets} ...`` (``train`` is also ``tls-assist train``)."""

from __future__ import annotations

import sys
from typing import Callable, Sequence


def _command(cmd: str) -> Callable[[Sequence[str]], int]:
    if cmd == "dataset":
        from tls_assist.training.dataset import main as ds_main

        return ds_main
    if cmd == "label-sheets":
        from tls_assist.training.label_sheets import main as sheets_main

        return sheets_main
    from tls_assist.training.train import main as train_main

    return train_main


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command as ``tls-assist`` runs its own (a user's mistake is one line and exit status 2)."""
    from tls_assist.cli.main import run_command

    argv = list(sys.argv[1:] if argv is None else argv)
    cmd = argv.pop(0) if argv and argv[0] in ("train", "dataset", "label-sheets") else "train"
    return run_command(f"python -m tls_assist.training {cmd}", lambda args: _command(cmd)(args), argv)

if __name__ == "__main__":
    raise SystemExit(main())
