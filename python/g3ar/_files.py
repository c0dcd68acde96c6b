"""The Python side's file writes, all through g3ar's atomic writer (`_core.write_file_atomically`:
a temporary file beside the target, fsync, rename; 'disk full' named with the path): a reader sees
the old file or the whole new one, as for every file the C++ side writes (docs/reliability.md)."""
import io
import os
from pathlib import Path
from typing import Union

from . import _core

PathLike = Union[str, os.PathLike]


def write_bytes(path: PathLike, data: bytes) -> Path:
    """Writes `data` to `path` atomically, creating its folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _core.write_file_atomically(path, bytes(data))
    return path


def write_text(path: PathLike, text: str) -> Path:
    """Writes `text` (UTF-8) to `path` atomically, creating its folder."""
    return write_bytes(path, text.encode("utf-8"))


def copy_file(source: PathLike, destination: PathLike) -> Path:
    """Copies `source`'s bytes to `destination` atomically (no metadata but the modification time)."""
    source = Path(source)
    written = write_bytes(destination, source.read_bytes())
    stat = source.stat()
    os.utime(written, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    return written


def save_figure(figure, path: PathLike, **savefig_options) -> bytes:
    """Renders a matplotlib figure as PNG into `path` atomically; returns the PNG's bytes."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", **savefig_options)
    write_bytes(path, buffer.getvalue())
    return buffer.getvalue()
