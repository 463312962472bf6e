"""Checks of a command's output paths, made before its work starts, so that a typo neither costs a finished run
nor overwrites what the command reads."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Mapping

from tls_assist.errors import InputError


def refuse_overwriting(outputs: Mapping[str, str | None], inputs: Iterable[tuple[str, str | Path]]) -> None:
    """InputError when an output option (its name -> the path given; None or "-" = stdout) is one of the
    ``inputs`` ((what it is, path): "the input frame", "the model file"...), the same file by any name: the command
    would overwrite what it reads."""
    wanted = {option: Path(path) for option, path in outputs.items() if path not in (None, "-")}
    for what, source in inputs if wanted else ():
        for option, out in wanted.items():
            if _same_file(out, Path(source)):
                raise InputError(f"{option} {out} is {what} {source}: writing there would overwrite it; write the "
                                 "output somewhere else")


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b) if a.exists() and b.exists() else a.resolve() == b.resolve()
    except (OSError, RuntimeError):  # RuntimeError: a symlink loop
        return False


def _first_existing(path: Path) -> Path:
    return next(a for a in (path, *path.parents) if a.exists() or a == a.parent)


def check_output_file(option: str, path: str, example: str) -> None:
    """An output file: not a folder, and its folder exists or can be created (it is created when written)."""
    out = Path(path)
    if out.is_dir():
        raise InputError(f"{option} {out} is a folder: give a file path, e.g. {out / example}")
    check_output_folder(option, out.parent.absolute(), shown=out)
    if out.exists() and not os.access(out, os.W_OK):
        raise InputError(f"{option} {out}: no permission to write it; give a path you can write")


def check_output_folder(option: str, folder: Path, shown: Path | None = None) -> None:
    """An output folder (or, with ``shown``, the folder of the output file ``shown``): it exists or can be
    created, and can be written."""
    is_target = shown is None
    shown = folder if shown is None else shown
    folder = folder.absolute()
    existing = _first_existing(folder)
    if not existing.is_dir():
        if existing == folder and is_target:
            raise InputError(f"{option} {shown} is an existing file: give a folder (created if missing)")
        cannot = "" if existing == folder else f", so {folder} cannot be created"
        raise InputError(f"{option} {shown}: {existing} is a file, not a folder{cannot}; give a path in a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(f"{option} {shown}: no permission to write in {existing}; give a path you can write")
