"""Settings for the whole suite.

make test runs the fast tests at idle priority beside the flights (the Makefile), where
a hypothesis example may wait hundreds of ms for a CPU: that lane loads the hypothesis
profile ``idle`` (``HYPOTHESIS_PROFILE=idle``), without the per-example deadline. The
examples and their count are the same as in test-fast.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("idle", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
