"""numba's ``njit`` and ``prange``, with a pure-Python fallback (the kernels then run slowly,
but run) — the one place the compiled kernels import them from.

Kernels are compiled on their first call, and numba itself is imported only then: importing a
module with kernels costs nothing, so a command that compiles nothing (``info``, ``export`` of a
session, ``--help``) never loads numba (≈ 0.3–0.5 s, issue 19 item 3). When a kernel compiles,
the kernels it calls (module globals, or attributes of a module it names) are compiled first and
put in place of their lazy stand-ins, so numba sees dispatchers. ``prange`` is numba's own,
imported when a module asks for it.

``cache=True`` needs somewhere to write: beside the source (``__pycache__``) or in the user's
cache folder. A service account with a read-only installation and HOME has neither, and numba
then refuses to compile at all ("cannot cache function …"); here the kernel is compiled without
a cache instead (slower start, same results)."""

from __future__ import annotations

import functools
import types
from typing import Any


def _compile(f, args: tuple, kwargs: dict):
    try:
        from numba import njit as _njit
    except ImportError:  # pragma: no cover - numba is a dependency
        return f
    try:
        return _njit(*args, **kwargs)(f)
    except RuntimeError as exc:
        if kwargs.get("cache") and "cannot cache" in str(exc):
            return _njit(*args, **{**kwargs, "cache": False})(f)
        raise


class LazyKernel:
    """A kernel compiled at its first call (or first use of a dispatcher attribute)."""

    def __init__(self, f, args: tuple, kwargs: dict) -> None:
        self.py_func = f
        self._args, self._kwargs = args, kwargs
        self._dispatcher: Any = None
        functools.update_wrapper(self, f)

    def compiled(self) -> Any:
        if self._dispatcher is None:
            g = self.py_func.__globals__
            names = self.py_func.__code__.co_names
            for name in names:  # the kernels it calls, compiled first and put in place
                v = g.get(name)
                if isinstance(v, LazyKernel):
                    g[name] = v.compiled()
                elif isinstance(v, types.ModuleType):
                    for attr in names:
                        w = getattr(v, attr, None)
                        if isinstance(w, LazyKernel):
                            setattr(v, attr, w.compiled())
            self._dispatcher = _compile(self.py_func, self._args, self._kwargs)
            if g.get(self.py_func.__name__) is self:
                g[self.py_func.__name__] = self._dispatcher
        return self._dispatcher

    def __call__(self, *args, **kwargs):
        return self.compiled()(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:  # signatures, overloads, … of the dispatcher
        if name.startswith("__") or name in ("py_func", "_args", "_kwargs", "_dispatcher"):
            raise AttributeError(name)
        return getattr(self.compiled(), name)


def njit(*args, **kwargs):
    """``numba.njit``, compiled at first call, falling back to no cache when the cache cannot
    be written."""
    if len(args) == 1 and callable(args[0]) and not kwargs:
        return LazyKernel(args[0], (), {})
    return lambda f: LazyKernel(f, args, kwargs)


def __getattr__(name: str) -> Any:
    if name == "prange":
        try:
            from numba import prange
        except ImportError:  # pragma: no cover
            return range
        return prange
    raise AttributeError(name)


__all__ = ["LazyKernel", "njit", "prange"]  # noqa: F822 - prange by __getattr__
