"""Reading users' text, JSON and .npz files with errors that name the file, the line and the problem; and
writing files atomically (a temporary name of the writer's own in the destination folder, renamed into place)."""

from __future__ import annotations

import glob
import json
import math
import os
import re
import secrets
import shutil
import tokenize
import zipfile
import zlib
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from keytween.errors import InputError
from keytween.limits import MAX_JSON_BYTES, MAX_JSON_DEPTH, MAX_JSON_DIGITS, MAX_NPZ_BYTES


def read_text(path: str | Path, max_bytes: int | None = None) -> str:
    """A UTF-8 text file's contents (a byte-order mark is accepted), refused above max_bytes before it is read."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        size = path.stat().st_size
        if max_bytes is not None and size > max_bytes:
            raise InputError(f"{path}: {size:,} bytes; the limit is {max_bytes:,}")
        return path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as error:
        raise InputError(f"{path}: not UTF-8 text ({error.reason} at byte {error.start})") from None
    except OSError as error:
        raise InputError(f"{path}: cannot be read ({error.strerror})") from None


_JSON_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"')
_LONG_NUMBER = re.compile(rf"[0-9]{{{MAX_JSON_DIGITS + 1},}}")


def parse_json(text: str, where: str, max_depth: int = MAX_JSON_DEPTH) -> object:
    """JSON text parsed after its nesting and the length of its numbers are checked (before the parser could
    recurse or convert a 5,000-digit integer); NaN, Infinity and numbers that overflow to them are refused.
    where: the file or field named in messages."""
    bare = _JSON_STRING.sub('""', text)  # brackets and digits inside strings are text, not structure
    if len(bare) > 0:
        codes = np.frombuffer(bare.encode("utf-8", "surrogatepass"), dtype=np.uint8)
        steps = (codes == ord("[")).astype(np.int32) + (codes == ord("{")) - (codes == ord("]")) - (codes == ord("}"))
        depth = int(np.cumsum(steps).max(initial=0))
        if depth > max_depth:
            raise InputError(f"{where}: the JSON is nested {depth:,} deep; the limit is {max_depth}")
    long_number = _LONG_NUMBER.search(bare)
    if long_number:
        raise InputError(
            f"{where}: a JSON number has {len(long_number.group()):,} digits; the limit is {MAX_JSON_DIGITS}"
        )

    def refuse_constant(name: str) -> None:
        raise InputError(f"{where}: {name} is not a JSON number (give a finite number)")

    def finite_float(literal: str) -> float:
        value = float(literal)
        if not math.isfinite(value):
            raise InputError(f"{where}: the number {literal[:40]} is too large for a 64-bit float")
        return value

    try:
        return json.loads(text, parse_constant=refuse_constant, parse_float=finite_float)
    except InputError:
        raise
    except json.JSONDecodeError as error:
        raise InputError(f"{where}: line {error.lineno}: not valid JSON ({error.msg}, column {error.colno})") from None
    except (RecursionError, ValueError) as error:  # a nesting or an integer the checks above let through
        raise InputError(f"{where}: unreadable JSON ({str(error)[:100]})") from None


def read_json(path: str | Path, max_bytes: int = MAX_JSON_BYTES) -> object:
    """A JSON file's parsed contents (parse_json's checks; refused above max_bytes before it is read)."""
    return parse_json(read_text(path, max_bytes), str(path))


def read_record(file: Path, version: int | tuple[int, ...], what: str, error: type[InputError] = InputError) -> dict:
    """A JSON object that keytween wrote with "format": version (or one of the versions given; what: its name
    in messages, e.g. "checkpoint config"); anything else raises `error` naming the file and the format found."""
    versions = (version,) if isinstance(version, int) else tuple(version)
    try:
        record = read_json(file)
    except InputError as problem:
        raise error(f"{file}: unreadable {what} ({str(problem).removeprefix(f'{file}: ')})") from None
    found = record.get("format") if isinstance(record, dict) else None
    if isinstance(found, bool) or found not in versions:
        stated = "?" if found is None else repr(found)
        expected = " or ".join(map(str, versions))
        raise error(f"{file}: {what} format {stated} is not {expected} (made by another keytween version?)")
    return record


# What a damaged .npz can raise while it is read: zipfile's errors, a bad deflate stream (zlib), an encrypted
# member or an unknown compression method, and a garbled .npy header (numpy tokenizes and parses it as Python).
_DAMAGED_NPZ = (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError, SyntaxError, tokenize.TokenError,
                zlib.error, NotImplementedError, RuntimeError)  # fmt: skip
_NPY_HEADERS = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}


def npz_directory(path: str | Path, max_bytes: int = MAX_NPZ_BYTES) -> dict[str, zipfile.ZipInfo]:
    """The members of a .npz by array name, refused when their uncompressed sizes (as the zip directory
    states them; reading stops there) add up to more than max_bytes. Nothing is decompressed."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        with zipfile.ZipFile(path) as archive:
            members = archive.infolist()
    except _DAMAGED_NPZ as error:
        raise InputError(f"{path}: not a readable .npz file ({str(error)[:200]})") from None
    total = sum(member.file_size for member in members)
    if total > max_bytes:
        raise InputError(f"{path}: its arrays hold {total:,} bytes uncompressed; the limit is {max_bytes:,}")
    return {member.filename.removesuffix(".npy"): member for member in members}


def _checked_header(archive: zipfile.ZipFile, member: zipfile.ZipInfo, path: Path, name: str):
    """(shape, dtype) of a .npz member from its .npy header, refused when the member is pickled objects or
    too small for the shape it claims."""
    with archive.open(member) as handle:
        version = np.lib.format.read_magic(handle)
        if version not in _NPY_HEADERS:
            raise InputError(f"{path}: array '{name}' has .npy version {version}; 1.0 or 2.0 is read")
        shape, _, dtype = _NPY_HEADERS[version](handle)
    if dtype.hasobject:
        raise InputError(f"{path}: array '{name}' holds Python objects, which are never loaded")
    if math.prod(shape) * dtype.itemsize > member.file_size:
        raise InputError(f"{path}: array '{name}' claims shape {shape}, more than its {member.file_size:,} bytes hold")
    return shape, dtype


def _npz_members(path: str | Path, names: Iterable[str], max_bytes: int, read: bool) -> dict:
    """Each named member's (shape, dtype) from its checked header, or (read) its array."""
    path = Path(path)
    wanted = set(names)
    directory = npz_directory(path, max_bytes)
    found: dict = {}
    try:
        with zipfile.ZipFile(path) as archive:
            for name, member in directory.items():
                if name not in wanted:
                    continue
                found[name] = _checked_header(archive, member, path, name)
                if read:
                    with archive.open(member) as handle:
                        found[name] = np.lib.format.read_array(handle, allow_pickle=False)
    except InputError:
        raise
    except _DAMAGED_NPZ as error:
        raise InputError(f"{path}: not a readable .npz file ({str(error)[:200]})") from None
    return found


def npz_shapes(path: str | Path, names: Iterable[str], max_bytes: int = MAX_NPZ_BYTES) -> dict[str, tuple[int, ...]]:
    """The shapes of the arrays of a .npz that are among `names`, from their headers alone (checked as
    read_npz checks them; no values decompressed)."""
    return {name: tuple(shape) for name, (shape, _) in _npz_members(path, names, max_bytes, False).items()}


def read_npz(path: str | Path, names: Iterable[str], max_bytes: int = MAX_NPZ_BYTES) -> dict[str, np.ndarray]:
    """The arrays of a .npz that are among `names` (others are never read), plain numbers or text only
    (never pickled objects): each array's header is checked against its member's size before it is read."""
    return _npz_members(path, names, max_bytes, True)


def save_tensors(tensors: dict, path: str | Path, metadata: dict[str, str] | None = None) -> None:
    """safetensors' save_file, with the file mode a plain open() gives (0666 less the umask): save_file
    alone makes files only their owner can read (0600), so a model folder shared with others or copied
    into a package would not load for anyone else."""
    import errno
    import os

    from safetensors import SafetensorError
    from safetensors.torch import save_file

    try:
        save_file(tensors, str(path), metadata=metadata)
    except SafetensorError as error:  # its I/O errors (a full disk) are no OSError: made one, for the CLI's line
        full = "No space" in str(error) or "too large" in str(error)
        raise OSError(
            errno.ENOSPC if full else errno.EIO, f"cannot write {Path(path).name} ({error})", str(path)
        ) from None
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def cache_dir() -> Path:
    """Where keytween caches corpora, parses and text embeddings: $KEYTWEEN_CACHE, else
    $XDG_CACHE_HOME/keytween, else ~/.cache/keytween."""
    if os.environ.get("KEYTWEEN_CACHE"):
        return Path(os.environ["KEYTWEEN_CACHE"]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "keytween"


def temp_path(path: str | Path) -> Path:
    """A temporary name for writing `path`, unique to this writer: `.<name>.<pid>.<random>.tmp` in its folder
    (the same file system, so the rename is atomic; concurrent writers of one file never share a name)."""
    path = Path(path)
    return path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"


def temp_files(path: str | Path) -> list[Path]:
    """The temporary files of writes of `path` (temp_path's names) that are in its folder now."""
    path = Path(path)
    return sorted(path.parent.glob(f".{glob.escape(path.name)}.*.tmp"))


def temp_writer_pid(temp: Path) -> int:
    """The process id in a temp_path name (-1 when there is none)."""
    parts = temp.name.split(".")
    return int(parts[-3]) if len(parts) >= 3 and parts[-3].isdigit() else -1


def writer_running(pid: int) -> bool:
    """Whether the process of a temp_path's writer still runs (one of another user's counts as running)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def atomic_write(path: str | Path, write: Callable[[Path], object], fsync: bool = False) -> Path:
    """Write a file by `write(temporary path)`, then rename it into place, so a reader sees the old file or
    the whole new one, never a part. fsync: flush it to the disk before the rename. The temporary file is
    removed if the write fails. Returns path."""
    path = Path(path)
    temp = temp_path(path)
    try:
        write(temp)
        if fsync:
            with open(temp, "rb") as handle:
                os.fsync(handle.fileno())
        os.replace(temp, path)
    finally:
        temp.unlink(missing_ok=True)
    return path


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8", fsync: bool = False) -> Path:
    """atomic_write of a text."""
    return atomic_write(path, lambda temp: temp.write_text(text, encoding=encoding), fsync)


def publish_folder(staging: Path, folder: Path) -> Path:
    """Put a completely written staging folder in the place of `folder` (an earlier output there is moved
    aside first and removed only once the new one is in place, so a failure leaves one or the other)."""
    folder = folder.absolute()
    aside = None
    if folder.exists():
        aside = staging.with_name(staging.name.removesuffix(".tmp") + "old.tmp")  # still temp_path's pattern
        os.replace(folder, aside)
    try:
        os.replace(staging, folder)
    except OSError:
        if aside is not None:
            os.replace(aside, folder)
        raise
    if aside is not None:
        shutil.rmtree(aside, ignore_errors=True)
    return folder
