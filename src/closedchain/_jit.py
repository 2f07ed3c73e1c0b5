"""Numba set-up shared by every compiled kernel.

numba's on-disk cache does not notice edits to functions that a cached function calls from another
module, so the cache directory is keyed on a hash of the package sources: any edit anywhere in the
package starts a fresh cache. ``NUMBA_CACHE_DIR`` set by the user still wins.

``NUMBA_DISABLE_JIT=1`` runs every kernel as plain Python with identical results (used by the tests).
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

import numba
from numba.core import event


def _source_hash() -> str:
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.rglob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


if not os.environ.get("NUMBA_CACHE_DIR"):
    _base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    numba.config.CACHE_DIR = str(_base / "closedchain" / f"numba-{_source_hash()}")

JIT_DISABLED = bool(numba.config.DISABLE_JIT)

COLD_COMPILE_S = 45
"""About how long the first compilation of the kernels takes on a 2-core machine [s] (see benchmarks/)."""


class _Announcer(event.Listener):
    """Prints one line before numba first compiles a closedchain kernel in this process."""

    def __init__(self, stream):
        self.stream = stream
        self.done = False

    def on_start(self, ev):
        if self.done:
            return
        module = getattr(getattr(ev.data.get("dispatcher"), "py_func", None), "__module__", "") or ""
        if module.startswith("closedchain"):
            self.done = True
            print(
                f"closedchain: compiling the simulation kernels (once per installed version; about {COLD_COMPILE_S} s "
                f"on 2 cores, then cached in {numba.config.CACHE_DIR})",
                file=self.stream or sys.stderr, flush=True,
            )

    def on_end(self, ev):
        pass


_announcer: _Announcer | None = None


def announce_compilation(stream=None) -> None:
    """Say on ``stream`` (default: stderr at that moment) when numba starts compiling closedchain's kernels."""
    global _announcer
    if JIT_DISABLED:
        return
    if _announcer is None:
        _announcer = _Announcer(stream)
        event.register("numba:compile", _announcer)
    _announcer.stream = stream


def kernel(fn):
    """Compile ``fn`` in nopython mode with on-disk caching (a no-op when the JIT is disabled)."""
    return numba.njit(cache=True, fastmath=False, error_model="numpy")(fn)


def loop_kernel(fn):
    """Compile ``fn`` like :func:`kernel`, releasing the GIL while it runs (so that threads run runs in parallel)."""
    return numba.njit(cache=True, fastmath=False, error_model="numpy", nogil=True)(fn)


def inner_kernel(fn):
    """A small stage that other kernels call once per row or step: inlined into its callers by numba.

    Compiled apart, every call would pass each field of each NamedTuple argument (a Model has some 30 arrays)
    and every stage would get a Python wrapper of its own, which for these arguments costs more to compile than
    the stage; inlined, neither happens. With the JIT disabled they are plain Python functions like the rest.
    """
    if JIT_DISABLED:
        return fn
    return numba.njit(cache=True, fastmath=False, error_model="numpy", inline="always")(fn)
