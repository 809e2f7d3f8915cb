"""Which code produced a table: the package version, the git commit, a fingerprint of the sources."""

from __future__ import annotations

import functools
import hashlib
import subprocess
from pathlib import Path

import offboard

__all__ = ["git_commit", "package_version", "source_fingerprint"]

_ROOT = Path(offboard.__file__).resolve().parent.parent


def package_version() -> str:
    """``offboard.__version__`` (the version of idapbc-offboard)."""
    return offboard.__version__


@functools.cache
def git_commit() -> str:
    """The commit of the checkout the package runs from (``-dirty`` with uncommitted changes), or ``unknown``."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=_ROOT, capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "offboard", "sim",
                                "config"], cwd=_ROOT, capture_output=True, text=True, timeout=10)
        return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


@functools.cache
def source_fingerprint() -> str:
    """16 hex digits of SHA-256 over the package's Python sources (offboard/ and sim/, path and content).

    Two installations give the same results for the same case only if they run the same code: a Ray cluster
    whose workers report another fingerprint is refused.
    """
    h = hashlib.sha256()
    for pkg in ("offboard", "sim"):
        base = _ROOT / pkg
        for f in sorted(base.rglob("*.py")):
            h.update(str(f.relative_to(_ROOT)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]
