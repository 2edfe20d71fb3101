"""A numba on-disk cache that also follows the sources a kernel inlines.

Numba keys a function's cache (``cache=True``) on its own file only. A kernel that
inlines jitted functions of other modules (the governor, the box, the RK4, …) would keep
a stale compiled body after an edit there. :func:`drop_stale_cache` keeps a stamp of
those sources next to the cache and, when it changes, drops the module's cached kernels
(they are then compiled once more).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType


def drop_stale_cache(kernel: object, stem: str, sources: Iterable[ModuleType]) -> None:
    """Drop ``stem``'s cached kernels (``<stem>.*.nbi|nbc`` in ``kernel``'s cache
    directory) unless the stamp of ``sources`` is the one stored there."""
    try:
        cache_dir = Path(kernel._cache._cache_path)  # type: ignore[attr-defined]
    except AttributeError:  # pragma: no cover - another numba layout: keep its cache
        return
    h = hashlib.sha256()
    for mod in sources:
        h.update(Path(str(mod.__file__)).read_bytes())
    stamp = h.hexdigest()
    stamp_file = cache_dir / f"{stem}.deps"
    try:
        if stamp_file.read_text() == stamp:
            return
    except OSError:
        pass
    try:
        for f in cache_dir.glob(f"{stem}.*.nb[ic]"):
            f.unlink(missing_ok=True)
        cache_dir.mkdir(parents=True, exist_ok=True)
        stamp_file.write_text(stamp)
    except OSError:  # pragma: no cover - read-only tree: numba then caches nowhere
        pass
