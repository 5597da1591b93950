"""Reading users' text and JSON files with errors that name the file, the line and the problem."""

from __future__ import annotations

import json
from pathlib import Path

from keytween.errors import InputError


def read_text(path: str | Path) -> str:
    """A UTF-8 text file's contents (a byte-order mark is accepted)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as error:
        raise InputError(f"{path}: not UTF-8 text ({error.reason} at byte {error.start})") from None
    except OSError as error:
        raise InputError(f"{path}: cannot be read ({error.strerror})") from None


def read_json(path: str | Path) -> object:
    """A JSON file's parsed contents."""
    try:
        return json.loads(read_text(path))
    except json.JSONDecodeError as error:
        raise InputError(f"{path}: line {error.lineno}: not valid JSON ({error.msg}, column {error.colno})") from None


def save_tensors(tensors: dict, path: str | Path, metadata: dict[str, str] | None = None) -> None:
    """safetensors' save_file, with the file mode a plain open() gives (0666 less the umask): save_file
    alone makes files only their owner can read (0600), so a model folder shared with others or copied
    into a package would not load for anyone else."""
    import os

    from safetensors.torch import save_file

    save_file(tensors, str(path), metadata=metadata)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)
