"""Compiled kernels for the tick's small-array arithmetic (numba, loaded on first use).

Per tick the self-collision rows and the safety stage's checks work on a handful of
pairs and ~15 joints, the classifier's feature stream, LSTM step and vote on a few
small arrays. In NumPy each of the
dozens of vector operations that takes costs 1–5 µs of call overhead, whatever the array
size, so they cost a few hundred µs; the same loops compiled cost a few µs a call.
A kernel is written as plain Python loops over NumPy arrays (floats, ints, bools; no
``None``), so that it reads as the math it states and runs uncompiled too.

``@kernel`` compiles on the first call (numba ``njit``, cached on disk next to the
source, so only the first process after an install pays the ~1 s per kernel). A kernel
may call other kernels, in its module or another: they are compiled into it. numba
keys a cached kernel on its own source file only, so a kernel's cache stamp here also
covers the files of every kernel it calls (else an edited callee in another file would
run stale inside its caller's cached code).
``QP_BIMANUAL_NO_JIT=1`` runs every kernel as plain Python (for debugging; ~100× slower).
"""

from __future__ import annotations

import os
import types
from collections.abc import Callable
from typing import Any

from qp_bimanual.deps import require


class kernel:
    """Decorator: ``fn`` compiled by numba (``njit``, cached) on its first call."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.py_func = fn
        self.__doc__, self.__name__ = fn.__doc__, fn.__name__
        self._call: Callable[..., Any] = self._first_call
        self._dispatcher: Any = None

    def __call__(self, *args: Any) -> Any:
        return self._call(*args)

    def _first_call(self, *args: Any) -> Any:
        if os.environ.get("QP_BIMANUAL_NO_JIT") == "1":
            self._call = self.py_func
        else:
            self._call = self.compiled()
        return self._call(*args)

    def compiled(self) -> Any:
        """The numba dispatcher (compiled lazily, once)."""
        if self._dispatcher is None:
            numba = require("numba", "the compiled kernels of the control tick")
            fn = self.py_func
            # kernels this one calls: numba sees their dispatchers, not these wrappers
            callees = {
                name: value.compiled()
                for name in fn.__code__.co_names
                if isinstance(value := fn.__globals__.get(name), kernel)
            }
            if callees:
                fn = types.FunctionType(
                    fn.__code__, {**fn.__globals__, **callees}, fn.__name__, fn.__defaults__
                )
            dispatcher = numba.njit(cache=True, nogil=True)(fn)
            if callees:
                _stamp_with_callees(dispatcher, callees.values())
            self._dispatcher = dispatcher
        return self._dispatcher


def _stamp_with_callees(dispatcher: Any, callees: Any) -> None:
    """Make ``dispatcher``'s cache stale whenever a callee's source changes: its index
    stamp becomes (own stamp, callees' stamps), which numba compares on every load.
    The stamp lives in numba's cache internals (``_cache._cache_file._source_stamp``,
    numba 0.6x); where they differ, the kernel is not cached at all (compiled once a
    process) rather than risk stale code."""
    try:
        cache_file = dispatcher._cache._cache_file
        stamps = [cache_file._source_stamp]
        stamps += [callee._cache._cache_file._source_stamp for callee in callees]
        cache_file._source_stamp = tuple(stamps)
    except AttributeError:
        from numba.core.caching import NullCache

        dispatcher._cache = NullCache()
