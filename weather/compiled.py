"""Optional compiled kernels: numba where it is installed (the ``fast`` extra).

Every kernel sits behind a function that runs its pure-numpy twin instead
when numba is missing, or when :data:`numba` is set to None (the tests do,
to compare the two). A kernel does the same float32 operations as its twin
and takes its random numbers and its transcendental functions (from numpy,
vectorised) as inputs, so the two agree to the bit. No ``parallel=True``:
sweeps run inside parallel episodes.
"""

from __future__ import annotations

try:
    import numba
except ImportError:  # the [fast] extra is optional: the numpy twins run instead
    numba = None


def jit(func):
    """Compile ``func`` with numba where installed (x / 0 gives inf or nan, as in numpy)."""
    return numba.njit(cache=True, error_model="numpy")(func) if numba is not None else func


def enabled() -> bool:
    """Whether the compiled kernels run (numba is installed and not switched off)."""
    return numba is not None
