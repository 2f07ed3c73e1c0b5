"""Numba set-up shared by every compiled kernel.

numba's on-disk cache does not notice edits to functions that a cached function calls from another
module, so the cache directory is keyed on a hash of the sources that compiled code depends on
(:func:`compiled_sources`): an edit to any of them starts a fresh cache, while an edit to the command line,
the figures or the reports keeps it. ``NUMBA_CACHE_DIR`` set by the user still wins.

``NUMBA_DISABLE_JIT=1`` runs every kernel as plain Python with identical results (used by the tests).

**Two tiers.** Compiling a loop costs tens of seconds once per installed version; running its Python source
costs about a millisecond per plant step. So a kernel whose compiled code is neither in memory nor in the cache
runs as plain Python where that is cheaper (see :func:`run_interpreted`): a kernel called from Python until
its interpreted calls have taken :data:`RENT_S` in this process, a loop when the work planned for it
(:func:`planned_steps`) is at most :data:`INTERPRET_MAX_STEPS` plant steps and its interpreted runs have taken
less than :data:`LOOP_RENT_S` in all, over every process of this installed version (then it is compiled once,
as renting stops paying once the rent reaches the price). Results are the same either way;
where Python's arithmetic raises (``math.sqrt(-1)``, a division by a zero float) while numba's gives NaN or
inf, the call is undone and run compiled. ``CLOSEDCHAIN_EXECUTION`` = ``auto`` (the default), ``compiled``
or ``interpreted`` sets the policy.
"""

from __future__ import annotations

import ast
import contextlib
import contextvars
import functools
import hashlib
import json
import os
import re
import sys
import time
import types
from pathlib import Path

import numba
import numpy as np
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


EXECUTION_MODES = ("auto", "compiled", "interpreted")
RENT_S = 1.0
"""Wall time a kernel called from Python may spend interpreted in one process before it is compiled [s]."""
INTERPRET_MAX_STEPS = 5000
"""Most plant steps of planned work that a loop not yet compiled runs interpreted (about 1-2 ms each) [-]."""

LOOP_RENT_S = 30.0
"""Wall time a loop may spend interpreted, summed over the processes of one installed version, before it is
compiled (about what compiling one loop takes on 2 cores) [s]."""

_INTERPRETED = contextvars.ContextVar("closedchain_interpreted", default=False)
_PLANNED = contextvars.ContextVar("closedchain_planned_steps", default=None)


def execution_mode() -> str:
    """The tier policy from ``CLOSEDCHAIN_EXECUTION`` (default ``auto``).

    Raises:
        ValueError: naming the variable and the allowed values.
    """
    mode = os.environ.get("CLOSEDCHAIN_EXECUTION", "auto").strip().lower() or "auto"
    if mode not in EXECUTION_MODES:
        raise ValueError(f"CLOSEDCHAIN_EXECUTION: allowed are {', '.join(EXECUTION_MODES)} "
                         f"(got {os.environ['CLOSEDCHAIN_EXECUTION']!r})")
    return mode


@contextlib.contextmanager
def planned_steps(n: int):
    """Say that the enclosed code will run about ``n`` plant steps in loops (runs, trials, a batch): a loop
    that is not compiled yet runs interpreted only if that plan is small. The outermost plan counts."""
    token = _PLANNED.set(int(n)) if _PLANNED.get() is None else None
    try:
        yield
    finally:
        if token is not None:
            _PLANNED.reset(token)


def is_compiled(dispatcher) -> bool:
    """Whether ``dispatcher``'s compiled code is at hand: compiled in this process or in the on-disk cache."""
    if dispatcher.overloads:
        return True
    cache = getattr(dispatcher, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    return bool(index) and os.path.exists(index)


def loop_runs_interpreted(loop, steps: int) -> bool:
    """Whether a loop kernel about to run ``steps`` plant steps should run interpreted (see the module's
    note on the two tiers); the work planned around it (:func:`planned_steps`) counts if larger."""
    if JIT_DISABLED or _INTERPRETED.get():
        return False
    mode = execution_mode()
    if mode != "auto":
        return mode == "interpreted"
    planned = max(steps, _PLANNED.get() or 0)
    return (planned <= INTERPRET_MAX_STEPS and not is_compiled(loop)
            and interpreted_seconds(loop) < LOOP_RENT_S)


def _rent_file() -> Path:
    return Path(numba.config.CACHE_DIR) / "interpreted-seconds.json"


def _rent_table() -> dict:
    try:
        table = json.loads(_rent_file().read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return table if isinstance(table, dict) else {}


def interpreted_seconds(loop) -> float:
    """Wall time ``loop`` has run interpreted so far, over every process of this installed version [s]."""
    value = _rent_table().get(loop.py_func.__qualname__, 0.0)
    return float(value) if isinstance(value, (int, float)) else 0.0


def _charge(loop, seconds: float) -> None:
    table = _rent_table()
    name = loop.py_func.__qualname__
    table[name] = float(table.get(name, 0.0) if isinstance(table.get(name), (int, float)) else 0.0) + seconds
    path = _rent_file()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(table), encoding="utf-8")
        os.replace(tmp, path)
    except OSError:
        pass  # a cache folder we cannot write only means the loop is compiled later


def call_loop(loop, steps: int, *args):
    """Call a loop kernel that will run about ``steps`` plant steps: compiled, or as Python where
    :func:`loop_runs_interpreted` says so (its time charged to the loop's rent)."""
    if not loop_runs_interpreted(loop, steps):
        return loop(*args)
    announce_interpreted(loop)
    start = time.perf_counter()
    try:
        return run_interpreted(loop, *args)
    finally:
        _charge(loop, time.perf_counter() - start)


_told_interpreted = False


def announce_interpreted(fn) -> None:
    global _told_interpreted
    if _told_interpreted or _announcer is None:
        return
    _told_interpreted = True
    print("closedchain: running the simulation loop as plain Python: it is not compiled yet, and a run this short "
          "ends sooner without compiling (longer work compiles it once; CLOSEDCHAIN_EXECUTION=compiled always does)",
          file=_announcer.stream or sys.stderr, flush=True)


def _arrays(value, found: dict) -> None:
    if isinstance(value, np.ndarray):
        if value.flags.writeable:
            found.setdefault(id(value), value)
    elif isinstance(value, tuple):
        for v in value:
            _arrays(v, found)


_twins: dict[int, types.FunctionType] = {}
_shadows: dict[int, dict] = {}


def python_twin(dispatcher) -> types.FunctionType:
    """The Python source of a kernel as a plain function whose globals (and closure) name the plain twins of
    the kernels it calls, so that an interpreted call never passes through a dispatcher."""
    twin = _twins.get(id(dispatcher))
    if twin is None:
        fn = dispatcher.py_func
        shadow = _shadow_globals(fn.__globals__)
        twin = _twins.get(id(dispatcher))  # made while the shadow was filled, if the kernel calls itself
        if twin is None:
            closure = fn.__closure__ and tuple(types.CellType(_plain(c.cell_contents)) for c in fn.__closure__)
            twin = types.FunctionType(fn.__code__, shadow, fn.__name__, fn.__defaults__, closure)
            _twins[id(dispatcher)] = twin
    return twin


def _plain(value):
    return python_twin(value) if isinstance(value, CPUDispatcher) else value


def _shadow_globals(globals_: dict) -> dict:
    shadow = _shadows.get(id(globals_))
    if shadow is None:
        shadow = _shadows[id(globals_)] = dict(globals_)
        for name, value in globals_.items():
            if isinstance(value, CPUDispatcher) and hasattr(value, "py_func"):
                shadow[name] = python_twin(value)
    return shadow


def run_interpreted(dispatcher, *args):
    """Call ``dispatcher``'s Python source with ``args`` (every kernel it calls runs as Python too, and numpy's
    floating-point warnings are off, as in compiled code). If Python's arithmetic raises where compiled code
    would go on with NaN or inf, the arrays among the arguments (inside NamedTuples too) are put back as they
    were and the compiled kernel runs instead."""
    found: dict = {}
    _arrays(args, found)
    saved = [(a, a.copy()) for a in found.values()]
    token = _INTERPRETED.set(True)
    try:
        with np.errstate(all="ignore"):
            return python_twin(dispatcher)(*args)
    except (ArithmeticError, ValueError):
        pass
    finally:
        _INTERPRETED.reset(token)
    for a, copy in saved:
        np.copyto(a, copy)
    return dispatcher(*args)


class _TieredDispatcher(CPUDispatcher):
    """A compiled kernel that runs its Python source while a caller runs interpreted (:func:`run_interpreted`)."""

    def __call__(self, *args, **kwargs):
        if _INTERPRETED.get():
            return self.py_func(*args, **kwargs)
        return super().__call__(*args, **kwargs)


class _InnerDispatcher(_TieredDispatcher):
    """A kernel compiled without a Python wrapper, for calls from other kernels.

    numba gives every compiled function a wrapper that converts each argument from Python objects, field by
    field for a NamedTuple (a Model has some 30 arrays). Generating it costs more compile time than many of the
    kernels themselves, and a kernel called only from other kernels never uses it. A call from Python goes to a
    second, wrapped copy of the same function, compiled (and cached) on the first such call; until then, while
    its calls cost less than :data:`RENT_S` in all, they run interpreted (see the module's note on the tiers).
    """

    def __call__(self, *args, **kwargs):
        if _INTERPRETED.get():
            return self.py_func(*args, **kwargs)
        entry = self.__dict__.get("_python_entry")
        if entry is None:
            fn = self.py_func
            copy = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__, fn.__defaults__, fn.__closure__)
            copy.__qualname__ = fn.__qualname__ + "__from_python"  # its own cache file
            copy.__doc__, copy.__module__ = fn.__doc__, fn.__module__
            entry = self._python_entry = numba.njit(**_OPTIONS)(copy)
            self._rent_left = RENT_S
        if self._rent_left > 0.0 and not kwargs and self._interpret_entry(entry):
            start = time.perf_counter()
            try:
                return run_interpreted(self, *args)
            finally:
                self._rent_left -= time.perf_counter() - start
        return entry(*args, **kwargs)

    def _interpret_entry(self, entry) -> bool:
        mode = execution_mode()
        if mode != "auto":
            return mode == "interpreted"
        if is_compiled(entry):
            self._rent_left = 0.0
            return False
        return True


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


def specialise(functions: dict, overrides: dict, suffix: str) -> dict:
    """Copies of ``functions`` (name -> kernel, all from one module) whose globals are that module's with
    ``overrides`` and the copies themselves in place of the originals, each compiled like its original and
    cached under its own name (qualname + ``__`` + suffix). So one piece of code serves another plant family
    with that family's stages."""
    if not functions:
        return {}
    first = next(iter(functions.values()))
    glb = {**as_python(first).__globals__, **overrides}
    copies = {}
    for name, fn in functions.items():
        py = as_python(fn)
        copy = types.FunctionType(py.__code__, glb, py.__name__, py.__defaults__, py.__closure__)
        copy.__qualname__ = f"{py.__qualname__}__{suffix}"
        copy.__doc__, copy.__module__ = py.__doc__, py.__module__
        if JIT_DISABLED:
            copies[name] = copy
        else:
            dispatcher = type(fn)(py_func=copy, locals={}, targetoptions=dict(fn.targetoptions))
            dispatcher.enable_caching()
            copies[name] = dispatcher
    glb.update(copies)
    return copies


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
    if JIT_DISABLED:
        return fn
    dispatcher = _TieredDispatcher(py_func=fn, locals={}, targetoptions=dict(
        fastmath=False, error_model="numpy", nogil=True, _nrt=False, nopython=True))
    dispatcher.enable_caching()
    return dispatcher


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
