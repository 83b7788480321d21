"""Whether a file or folder of fjr-cosim's cache may be trusted, as ssh
trusts ``~/.ssh``: it belongs to the user running, and no one else may
write to it (neither group- nor world-writable). A cache that fails is not
used: what it holds could have been put there by someone else, and what
it holds gets loaded (the compiled kernels, unpacked FMUs)."""

from __future__ import annotations

import os
import stat
from pathlib import Path

OTHERS_WRITE = stat.S_IWGRP | stat.S_IWOTH


def why_untrusted(path: Path, st: os.stat_result | None = None) -> str | None:
    """Why ``path`` (its lstat ``st`` if known) may not be trusted, or None."""
    try:
        st = st or os.lstat(path)
    except OSError:
        return None          # nothing there to trust (what uses it says why it cannot)
    if stat.S_ISLNK(st.st_mode):
        return f"{path} is a symbolic link"
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        return f"{path} belongs to user id {st.st_uid}, not to the user running ({os.getuid()})"
    if st.st_mode & OTHERS_WRITE:
        return f"{path} may be written by others (mode {stat.filemode(st.st_mode)})"
    return None


def private_folder(path: Path) -> Path:
    """``path`` made a folder (mode 0700 where it is new), with its missing parents."""
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    return path
