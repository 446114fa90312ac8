"""A cache of converted models (ONNX files, OpenVINO IR), keyed by a hash of the weights.

Layout: ``<root>/<weights digest>/<kind>/model.{onnx,xml,bin}`` with root = env TRAILNAV_CACHE or
``~/.cache/trailnav``. Entries are written to a temporary folder and renamed into place, so a killed export
never leaves a half-written model that a later run would trust.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable


def cache_root() -> Path:
    env = os.environ.get("TRAILNAV_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "trailnav"


def cached(digest: str, kind: str, filename: str, build: Callable[[Path], None],
           root: str | Path | None = None) -> Path:
    """The path of ``filename`` in the cache entry (digest, kind); ``build(folder)`` creates it if absent."""
    entry = Path(root or cache_root()) / digest / kind
    target = entry / filename
    if target.is_file():
        return target
    entry.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{kind}-", dir=entry.parent))
    try:
        build(tmp)
        if not (tmp / filename).is_file():
            raise RuntimeError(f"building the {kind} cache entry did not write {filename}")
        try:
            os.replace(tmp, entry)
        except OSError:  # another process finished first (non-empty target folder): use theirs
            if not target.is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return target
