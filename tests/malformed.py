"""Makers of .npz files, good and malformed: shared by the suite's hostile-input tests, by
tools/hostile_cases.py, which measures the same cases under `ulimit -v`, and by benchmarks/hostile.py."""

from __future__ import annotations

import io
import zipfile

import numpy as np


def npz(**arrays) -> bytes:
    """The bytes of an uncompressed .npz holding these arrays."""
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def edit_member(content: bytes, member: str, old: bytes, new: bytes) -> bytes:
    """The .npz (or any zip) content with `old` replaced by `new` in one member, the others as they were."""
    source, out = zipfile.ZipFile(io.BytesIO(content)), io.BytesIO()
    with zipfile.ZipFile(out, "w") as target:
        for name in source.namelist():
            data = source.read(name)
            target.writestr(name, data.replace(old, new) if name == member else data)
    return out.getvalue()
