"""imucal: record, calibrate and characterise MPU-6050 IMUs, and reconstruct attitude from logs.

The Python API (README, "Python API"): :func:`load`, :func:`calibrate`, :func:`drift`,
:func:`fuse`, :func:`tempcal` (defined in :mod:`imucal.api`, imported on first use so that ``import imucal``
stays light).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"
__all__ = ["ImucalError", "__version__", "calibrate", "drift", "fuse", "load", "tempcal"]

if TYPE_CHECKING:
    from imucal.api import calibrate, drift, fuse, load, tempcal
    from imucal.errors import ImucalError

_API = {"load", "calibrate", "drift", "fuse", "tempcal"}


def __getattr__(name: str) -> Any:
    if name in _API:
        from imucal import api

        return getattr(api, name)
    if name == "ImucalError":
        from imucal.errors import ImucalError

        return ImucalError
    raise AttributeError(f"module 'imucal' has no attribute {name!r}")
