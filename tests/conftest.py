"""Settings for the whole suite.

make test runs the fast tests at idle priority beside the flights (the Makefile), where
a hypothesis example may wait hundreds of ms for a CPU: that lane loads the hypothesis
profile ``idle`` (``HYPOTHESIS_PROFILE=idle``), without the per-example deadline. The
examples and their count are the same as in test-fast.

Before each test whose checks depend on timing (``slow`` and not ``untimed``, or
``realtime``), the garbage collector collects and then freezes what is alive, as the
slave does after its start-up: a full collection in this long-lived process scans every
object that the collection of ~1900 tests and the earlier flights left (60–100 ms here
for the imports alone, under load), and a test that runs a loop in this process (the
minimal master's silence timing, Betaflight's 150 ms RC-loss threshold) would see it as
a stall. Frozen objects are never scanned again (refcounting still frees them).
"""

from __future__ import annotations

import gc
import os

import pytest
from hypothesis import settings

settings.register_profile("idle", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


def _timing_sensitive(item: pytest.Item) -> bool:
    slow, untimed = item.get_closest_marker("slow"), item.get_closest_marker("untimed")
    return bool(slow and not untimed) or item.get_closest_marker("realtime") is not None


def pytest_runtest_setup(item: pytest.Item) -> None:
    """Collect and freeze before a timing-sensitive test (the module docstring)."""
    if _timing_sensitive(item):
        gc.collect()
        gc.freeze()
