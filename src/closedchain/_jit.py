"""Numba set-up shared by every compiled kernel.

numba's on-disk cache does not notice edits to functions that a cached function calls from another
module, so the cache directory is keyed on a hash of the sources that compiled code depends on
(:func:`compiled_sources`): an edit to any of them starts a fresh cache, while an edit to the command line,
the figures or the reports keeps it. ``NUMBA_CACHE_DIR`` set by the user still wins.

``NUMBA_DISABLE_JIT=1`` runs every kernel as plain Python with identical results (used by the tests).
"""

from __future__ import annotations

import ast
import functools
import hashlib
import os
import re
import sys
import types
from pathlib import Path

import numba
from numba.core import event
from numba.core.registry import CPUDispatcher


_DEFINES_KERNELS = re.compile(r"^@(inner_|loop_)?kernel\b|\bloop_kernel\(", re.M)


def _imported_modules(path: Path, root: Path) -> set[Path]:
    """The package's modules that ``path`` imports names from (relative imports; packages' __init__ left out)."""
    package = path.relative_to(root.parent).parent.parts
    found = set()
    for node in ast.parse(path.read_bytes()).body:
        if isinstance(node, ast.ImportFrom) and node.level:
            base = root.parent.joinpath(*package[: len(package) - node.level + 1])
            names = [node.module] if node.module else [alias.name for alias in node.names]
            for name in names:
                candidate = base.joinpath(*name.split(".")).with_suffix(".py")
                if candidate.exists():
                    found.add(candidate)
    return found


def compiled_sources() -> list[Path]:
    """The modules that compiled code depends on: those that define kernels and the package modules they
    import from (numba freezes imported constants such as ``model.ROLLING`` into the kernels)."""
    root = Path(__file__).parent
    kernels = {path for path in root.rglob("*.py") if _DEFINES_KERNELS.search(path.read_text(encoding="utf-8"))}
    sources = {Path(__file__)} | kernels
    for path in kernels:
        sources |= _imported_modules(path, root)
    return sorted(sources)


def _source_hash() -> str:
    digest = hashlib.sha256()
    root = Path(__file__).parent
    for path in compiled_sources():
        digest.update(path.relative_to(root).as_posix().encode())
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


_OPTIONS = dict(cache=True, fastmath=False, error_model="numpy", _nrt=True)  # _nrt: see loop_kernel


class _InnerDispatcher(CPUDispatcher):
    """A kernel compiled without a Python wrapper, for calls from other kernels.

    numba gives every compiled function a wrapper that converts each argument from Python objects, field by
    field for a NamedTuple (a Model has some 30 arrays). Generating it costs more compile time than many of the
    kernels themselves, and a kernel called only from other kernels never uses it. A call from Python goes to a
    second, wrapped copy of the same function, compiled (and cached) on the first such call.
    """

    def __call__(self, *args, **kwargs):
        entry = self.__dict__.get("_python_entry")
        if entry is None:
            fn = self.py_func
            copy = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__, fn.__defaults__, fn.__closure__)
            copy.__qualname__ = fn.__qualname__ + "__from_python"  # its own cache file
            copy.__doc__, copy.__module__ = fn.__doc__, fn.__module__
            entry = self._python_entry = numba.njit(**_OPTIONS)(copy)
        return entry(*args, **kwargs)


def kernel(fn=None, *, allocates: bool = False):
    """Compile ``fn`` in nopython mode with on-disk caching (a no-op when the JIT is disabled).

    The compiled code called from other kernels has no Python wrapper (see :class:`_InnerDispatcher`); calling
    the kernel from Python works as usual.

    A kernel counts no references (see :func:`loop_kernel`) unless it ``allocates``: one that makes an array,
    or calls a kernel that returns one, says so with ``@kernel(allocates=True)``. (numba refuses to compile an
    allocation without reference counting, so a forgotten ``allocates`` fails loudly; a kernel that counts no
    references must not return an array, which numba refuses too.) Called from Python, every kernel counts
    references (its wrapped copy).
    """
    if fn is None:
        return functools.partial(kernel, allocates=allocates)
    if JIT_DISABLED:
        return fn
    options = {k: v for k, v in _OPTIONS.items() if k != "cache"}
    dispatcher = _InnerDispatcher(py_func=fn, locals={}, targetoptions=dict(
        options, nopython=True, no_cpython_wrapper=True, no_cfunc_wrapper=True, _nrt=allocates))
    dispatcher.enable_caching()
    return dispatcher


def as_python(fn):
    """The plain Python function behind a kernel (itself when the JIT is disabled)."""
    return getattr(fn, "py_func", fn)


def loop_kernel(fn):
    """Compile ``fn`` like :func:`kernel`, releasing the GIL while it runs (so that threads run runs in parallel),
    and without reference counting.

    A loop kernel works on arrays its caller owns and holds them for the whole call, so counting references to
    them is work for nothing: numba writes an increment or decrement for every array field of a NamedTuple each
    time one is bound or released (with the stages inlined, about 3,400 of them in the paper loop, four fifths of
    its code before optimisation, and most of its compile time). Without it the kernel may not allocate (numba
    refuses to compile an allocation, so that cannot slip in), and the kernels it calls must not return new
    arrays to it (tests/test_jit.py checks every loop's calls).
    """
    return numba.njit(cache=True, fastmath=False, error_model="numpy", nogil=True, _nrt=False)(fn)


def inner_kernel(fn):
    """A stage that other kernels call from one place, or once per row or step: inlined into its callers by numba.

    Compiled apart, a kernel is optimised and turned into machine code once for itself and once more inside
    every compiled caller, with all it calls (numba links each callee's code into the caller's module). A stage
    with one caller costs that work twice for nothing, and a small stage called per row passes every field of
    every NamedTuple argument at each call. Inlined, neither happens. With the JIT disabled they are plain
    Python functions like the rest.
    """
    if JIT_DISABLED:
        return fn
    options = {k: v for k, v in _OPTIONS.items() if k != "cache"}
    dispatcher = _InnerDispatcher(py_func=fn, locals={}, targetoptions=dict(
        options, nopython=True, no_cpython_wrapper=True, no_cfunc_wrapper=True, inline="always"))
    dispatcher.enable_caching()
    return dispatcher
