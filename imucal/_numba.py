"""numba's ``njit`` and ``prange``, with a pure-Python fallback (the kernels then run slowly,
but run) — the one place the compiled kernels import them from.

``cache=True`` needs somewhere to write: beside the source (``__pycache__``) or in the user's
cache folder. A service account with a read-only installation and HOME has neither, and numba
then refuses to compile at all ("cannot cache function …"); here the kernel is compiled without
a cache instead (slower start, same results)."""

from __future__ import annotations

from typing import Any

_njit: Any
prange: Any
try:
    from numba import njit as _njit
    from numba import prange
except ImportError:  # pragma: no cover - numba is a dependency
    prange = range
    _njit = None


def _compile(f, args: tuple, kwargs: dict):
    if _njit is None:  # pragma: no cover
        return f
    try:
        return _njit(*args, **kwargs)(f)
    except RuntimeError as exc:
        if kwargs.get("cache") and "cannot cache" in str(exc):
            return _njit(*args, **{**kwargs, "cache": False})(f)
        raise


def njit(*args, **kwargs):
    """``numba.njit``, falling back to no cache when the cache cannot be written."""
    if len(args) == 1 and callable(args[0]) and not kwargs:
        return _compile(args[0], (), {})
    return lambda f: _compile(f, args, kwargs)


__all__ = ["njit", "prange"]
