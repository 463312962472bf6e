"""``python -m tls_assist.training {train,dataset} ...`` (the lead wires ``train`` as ``tls-assist train``)."""

from __future__ import annotations

import sys
from typing import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    cmd = argv.pop(0) if argv and argv[0] in ("train", "dataset") else "train"
    if cmd == "dataset":
        from tls_assist.training.dataset import main as ds_main

        return ds_main(argv)
    from tls_assist.training.train import main as train_main

    return train_main(argv)


if __name__ == "__main__":
    raise SystemExit(main())
