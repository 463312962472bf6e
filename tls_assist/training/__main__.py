"""``python -m tls_assist.training {train,dataset,label-sheets} ...`` (``train`` is also ``tls-assist train``)."""

from __future__ import annotations

import sys
from typing import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    cmd = argv.pop(0) if argv and argv[0] in ("train", "dataset", "label-sheets") else "train"
    if cmd == "dataset":
        from tls_assist.training.dataset import main as ds_main

        return ds_main(argv)
    if cmd == "label-sheets":
        from tls_assist.training.label_sheets import main as sheets_main

        return sheets_main(argv)
    from tls_assist.training.train import main as train_main

    return train_main(argv)


if __name__ == "__main__":
    raise SystemExit(main())
