"""Shared fixtures: compiled systems are cached per (scenario, overrides)."""

from __future__ import annotations

import functools
import os

import pytest

# the suite tests the compiled kernels; tests/test_tiers.py checks that the Python tier gives the same answers
os.environ.setdefault("CLOSEDCHAIN_EXECUTION", "compiled")
# figures are drawn here, not in forked workers: a test runner's worker runs threads (its messaging, Ray's), and a
# fork copies their locks as they are (tests/test_drawing.py lifts this)
os.environ.setdefault("CLOSEDCHAIN_DRAW_WORKERS", "1")

from closedchain import compile_scenario, load_scenario


@functools.lru_cache(maxsize=None)
def _system(name: str, overrides: tuple[str, ...]):
    return compile_scenario(load_scenario(name, list(overrides)))


@pytest.fixture
def system_of():
    """system_of("paper", "simulation.duration=0.1", ...) -> a compiled System (cached)."""

    def make(name: str, *overrides: str):
        return _system(name, tuple(overrides))

    return make
