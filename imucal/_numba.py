"""numba's ``njit`` and ``prange``, with a pure-Python fallback (the kernels then run slowly,
but run) — the one place the compiled kernels import them from.

Kernels are compiled on their first call, and numba itself is imported only then: importing a
module with kernels costs nothing, so a command that compiles nothing (``info``, ``export`` of a
session, ``--help``) never loads numba (≈ 0.3–0.5 s, issue 19 item 3). When a kernel compiles,
the kernels it calls (module globals, or attributes of a module it names) are compiled first and
put in place of their lazy stand-ins, so numba sees dispatchers. ``prange`` is numba's own,
imported when a module asks for it.

Inside ``with plain_below(rows)`` a kernel not compiled yet in this process, called on at most
``rows`` rows (its longest array argument), runs as plain Python instead — its own source,
interpreted, and the kernels it calls likewise — while numba is not loaded. For a short
recording that is faster end to end: loading numba and a kernel from its cache costs ≈ 0.5–1 s,
interpreting a per-sample loop over a few thousand samples tens of milliseconds. Once numba is
loaded (another kernel ran compiled), a kernel loads from its cache (≈ 25–100 ms, once) instead
of being interpreted again at every call (≈ 10 µs a row: gyro_scale's grid interpreted the
strapdown over a recording 3–24 times in a process that had numba loaded already). The caller
chooses it for kernels of plain arithmetic that are cheap per sample (``analysis/fuse.py``,
``analysis/calibrate.py``), whose interpreted result is the compiled one to the bit
(``tests/test_startup.py`` runs both). A kernel too slow interpreted names a vectorised twin,
``njit(..., plain=twin)`` (same arguments, same outputs to rounding, a test beside it keeps them
equal); it then decides at every call, also after it was compiled, so a result depends only on
the input and the caller, not on what ran before in the process. A twin equal to its kernel to
the last bit (a test keeps it so) may say ``njit(..., plain=twin, exact_above=rows)``: called on
at least that many rows while numba is loaded already in the process, the compiled kernel runs
even inside ``plain_below`` — the same bits, and cheaper there than the twin once numba's import
is paid (loading one kernel from its cache ≈ 25 ms; a process that never loads numba runs the
twin as before). ``IMUCAL_JIT=always`` in the
environment turns it off (every kernel compiled).

The package build compiles every kernel ahead (``imucal/_warmup.py``, which ``setup.py`` runs
on the built modules), so that ``pip install .`` installs numba's cache beside the sources and
a first run loads the kernels instead of compiling them; where numba cannot use that cache
(another CPU, numba or Python, an editable install), a kernel compiles at its first call as
before.

``cache=True`` needs somewhere to write: beside the source (``__pycache__``) or in the user's
cache folder. A service account with a read-only installation and HOME has neither, and numba
then refuses to compile at all ("cannot cache function …"); here the kernel is compiled without
a cache instead (slower start, same results)."""

from __future__ import annotations

import contextlib
import functools
import os
import sys
import types
from collections.abc import Callable, Iterator
from contextvars import ContextVar
from typing import Any

_plain_rows: ContextVar[int] = ContextVar("imucal_plain_rows", default=0)


@contextlib.contextmanager
def plain_below(rows: int) -> Iterator[None]:
    """Within: kernels not compiled yet, called on at most ``rows`` rows, run as plain Python
    (see the module's docstring)."""
    token = _plain_rows.set(0 if os.environ.get("IMUCAL_JIT") == "always" else int(rows))
    try:
        yield
    finally:
        _plain_rows.reset(token)


def _rows(args: tuple) -> int:
    """The longest array argument's length (0 for scalars only)."""
    return max((a.shape[0] for a in args if len(getattr(a, "shape", ())) > 0), default=0)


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
        kwargs = dict(kwargs)
        self.plain = kwargs.pop("plain", None)
        self.exact_above: int | None = kwargs.pop("exact_above", None)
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
            if g.get(self.py_func.__name__) is self and self.plain is None:
                g[self.py_func.__name__] = self._dispatcher
        return self._dispatcher

    def __call__(self, *args, **kwargs):
        if self._dispatcher is None or self.plain is not None:
            limit = _plain_rows.get()
            rows = _rows(args)
            if limit and rows <= limit:
                if self.plain is not None:
                    if self.exact_above is None or rows < self.exact_above or \
                            "numba" not in sys.modules:
                        return self.plain(*args, **kwargs)
                    return self.compiled()(*args, **kwargs)  # the twin's bits, compiled
                if "numba" not in sys.modules:  # loading numba costs more than interpreting
                    return self.py_func(*args, **kwargs)
        return self.compiled()(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:  # signatures, overloads, … of the dispatcher
        if name.startswith("__") or name in ("py_func", "plain", "exact_above", "_args", "_kwargs",
                                             "_dispatcher"):
            raise AttributeError(name)
        return getattr(self.compiled(), name)


def njit(*args, **kwargs):
    """``numba.njit``, compiled at first call, falling back to no cache when the cache cannot
    be written; ``plain=twin``: what runs instead under :func:`plain_below`."""
    if len(args) == 1 and callable(args[0]) and not kwargs:
        return LazyKernel(args[0], (), {})
    return lambda f: LazyKernel(f, args, kwargs)


@contextlib.contextmanager
def on_compile(callback: Callable[[], None]) -> Iterator[None]:
    """Within: ``callback()`` once, when numba starts compiling a kernel — not when it loads
    one from its cache, nor when the kernel is compiled already in this process (numba's
    ``numba:compile`` event, which its cache hits do not raise). For a notice such as the live
    view's "compiling …" that is true only when there is compiling to wait for (session 5, N4:
    a timer said it whenever loading took long on a busy machine)."""
    try:
        from numba.core import event
    except ImportError:  # pragma: no cover - numba is a dependency
        yield
        return
    called = False

    class _Notice(event.Listener):
        def on_start(self, ev) -> None:
            nonlocal called
            if not called:
                called = True
                callback()

        def on_end(self, ev) -> None:
            pass

    with event.install_listener("numba:compile", _Notice()):
        yield


def __getattr__(name: str) -> Any:
    if name == "prange":
        try:
            from numba import prange
        except ImportError:  # pragma: no cover
            return range
        return prange
    raise AttributeError(name)


__all__ = ["LazyKernel", "njit", "on_compile", "plain_below", "prange"]  # noqa: F822 - prange by __getattr__
