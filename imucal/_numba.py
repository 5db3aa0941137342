"""numba's ``njit`` and ``prange``, with a pure-Python fallback (the kernels then run slowly,
but run) — the one place the compiled kernels import them from."""

try:
    from numba import njit, prange
except ImportError:  # pragma: no cover - numba is a dependency
    prange = range

    def njit(*args, **kwargs):
        def wrap(f):
            return f
        return wrap if not args or not callable(args[0]) else args[0]

__all__ = ["njit", "prange"]
