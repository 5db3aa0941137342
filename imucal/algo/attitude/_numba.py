"""numba import with a pure-Python fallback (the kernels then run slowly, but run)."""

try:
    from numba import njit
except ImportError:  # pragma: no cover
    def njit(*args, **kwargs):
        def wrap(f):
            return f
        return wrap if not args or not callable(args[0]) else args[0]

__all__ = ["njit"]
