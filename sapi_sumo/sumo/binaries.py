"""Locate SUMO's executables and tools as installed by the `eclipse-sumo` wheel.

Nothing here hard-codes a path: the wheel's `sumo` package knows its own SUMO_HOME.
"""

from __future__ import annotations

import os
import shutil
from functools import lru_cache
from pathlib import Path


@lru_cache(maxsize=1)
def sumo_home() -> Path:
    """SUMO_HOME of the installed SUMO (the wheel's, else the environment's)."""
    try:
        import sumo  # the eclipse-sumo wheel

        return Path(sumo.SUMO_HOME)
    except ImportError:
        env = os.environ.get("SUMO_HOME")
        if env:
            return Path(env)
        raise RuntimeError("SUMO not found: install eclipse-sumo or set SUMO_HOME") from None


def binary(name: str) -> str:
    """Absolute path of a SUMO executable such as `netconvert` or `sumo`."""
    candidate = sumo_home() / "bin" / name
    if candidate.exists():
        return str(candidate)
    found = shutil.which(name)
    if found:
        return found
    raise RuntimeError(f"SUMO executable {name!r} not found under {sumo_home()}/bin or PATH")


def sumo_version() -> str:
    import sumolib

    return getattr(sumolib, "__version__", None) or _version_from_libsumo()


def _version_from_libsumo() -> str:
    import libsumo

    return str(libsumo.getVersion()[1]) if hasattr(libsumo, "getVersion") else "unknown"
