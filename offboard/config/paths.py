"""Where the shipped TOML files (``config/``) are: in the source tree, or installed under ``<prefix>/share``.

Search order of :func:`config_dir`: the environment variable ``IDAPBC_CONFIG``; the ``config/`` folder beside the
package (a clone, or an editable install); ``<sys.prefix>/share/idapbc-offboard/config`` (a regular
``pip install .``, which installs the files there as data files).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = ["config_dir"]

_SOURCE = Path(__file__).resolve().parents[2] / "config"
_INSTALLED = Path(sys.prefix) / "share" / "idapbc-offboard" / "config"


def config_dir() -> Path:
    """The folder of the shipped configuration files (vehicles/, desired/, tasks/, links/, scenarios/, emulator/).

    Raises
    ------
    FileNotFoundError
        If ``IDAPBC_CONFIG`` names a missing folder. Otherwise the source-tree path is returned even when it is
        missing, so that the error that follows names the file looked for.
    """
    env = os.environ.get("IDAPBC_CONFIG")
    if env:
        p = Path(env)
        if not p.is_dir():
            raise FileNotFoundError(f"IDAPBC_CONFIG={env} is not a folder of configuration files")
        return p
    if _SOURCE.is_dir() or not _INSTALLED.is_dir():
        return _SOURCE
    return _INSTALLED
