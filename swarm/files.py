"""Checks of the files a user names, made before any work: a readable regular file, of a bounded size.

The command lines check their input files with them, and so do the library's own readers of such files (a
Zenoh configuration file, a key): a FIFO would hold a reader, ``/dev/zero`` would be read for ever.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path


def read_small_file(option: str, path: Path | str, limit: int) -> bytes:
    """The bytes of regular file ``path`` if it holds at most ``limit``; ValueError naming ``option`` otherwise.

    Opened without blocking (a FIFO cannot stall the caller) and read at most ``limit + 1`` bytes (so
    ``/dev/zero`` or a growing file cannot be read forever).
    """
    shown = f"{option}={path}" if option else str(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise ValueError(f"{shown}: no such file") from None
    except OSError as error:
        raise ValueError(f"{shown}: cannot read it: {error.strerror}") from None
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise ValueError(f"{shown}: is a directory, not a file")
        if not stat.S_ISREG(info.st_mode):
            raise ValueError(f"{shown}: not a regular file")
        if info.st_size > limit:
            raise ValueError(f"{shown}: {info.st_size} bytes: larger than {limit} bytes")
        try:
            data = os.read(fd, limit + 1)
        except OSError as error:
            raise ValueError(f"{shown}: cannot read it: {error.strerror}") from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise ValueError(f"{shown}: larger than {limit} bytes")
    return data


def check_input_file(option: str, path: Path | str, limit: int | None = None) -> int:
    """ValueError naming ``option`` unless ``path`` is a readable regular file (of at most ``limit`` bytes);
    its size."""
    shown = f"{option}={path}" if option else str(path)
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise ValueError(f"{shown}: no such file") from None
    except OSError as error:
        raise ValueError(f"{shown}: cannot read it: {error.strerror}") from None
    if stat.S_ISDIR(info.st_mode):
        raise ValueError(f"{shown}: is a directory, not a file")
    if not stat.S_ISREG(info.st_mode):
        raise ValueError(f"{shown}: not a regular file")
    if limit is not None and info.st_size > limit:
        raise ValueError(f"{shown}: {info.st_size} bytes: larger than {limit} bytes")
    if not os.access(path, os.R_OK):
        raise ValueError(f"{shown}: cannot read it: permission denied")
    return info.st_size
