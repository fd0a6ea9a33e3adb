"""Atomic output: every file is written to a temporary sibling and renamed into place.

A crash or an error mid-write leaves either the old file or nothing, never a partial one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable

from quatanim.errors import OutputError


def write_files_atomically(files: Iterable[tuple[str, bytes]]) -> None:
    """Write several files so that each one appears whole, or not at all.

    All temporaries are written first; only when every one succeeded are they renamed, in
    order (so write dependencies such as a ``.bin`` before the ``.gltf`` that names it).
    The last file is the main output: its folder must exist.
    """
    files = list(files)
    staged: list[tuple[str, str]] = []
    current = files[-1][0] if files else ""  # the output being written (for messages)
    try:
        main_dir = os.path.dirname(os.path.abspath(files[-1][0])) if files else ""
        if files and not os.path.isdir(main_dir):
            raise OutputError(f"{files[-1][0]}: output folder {main_dir} does not exist")
        for path, data in files:
            current = path
            directory = os.path.dirname(os.path.abspath(path))
            os.makedirs(directory, exist_ok=True)  # e.g. textures/ beside a copied .gltf
            fd, tmp = tempfile.mkstemp(
                prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=directory
            )
            staged.append((tmp, path))
            with os.fdopen(fd, "wb") as f:
                f.write(data)
        for tmp, path in staged:
            current = path
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        staged.clear()
    except OSError as exc:
        # (named as the output, not as the temporary beside it the error may be about)
        raise OutputError(f"{current}: cannot write: {exc.strerror}") from exc
    finally:
        for tmp, _ in staged:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


def same_file(a: str, b: str) -> bool:
    """True when both paths name one existing file (so writing `b` would overwrite `a`)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False
