"""Numba set-up shared by every compiled kernel.

numba's on-disk cache does not notice edits to functions that a cached function calls from another
module, so the cache directory is keyed on a hash of the package sources: any edit anywhere in the
package starts a fresh cache. ``NUMBA_CACHE_DIR`` set by the user still wins.

``NUMBA_DISABLE_JIT=1`` runs every kernel as plain Python with identical results (used by the tests).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba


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


def kernel(fn):
    """Compile ``fn`` in nopython mode with on-disk caching (a no-op when the JIT is disabled)."""
    return numba.njit(cache=True, fastmath=False, error_model="numpy")(fn)
