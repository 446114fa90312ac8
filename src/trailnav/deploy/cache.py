"""A cache of converted models (ONNX files, OpenVINO IR), keyed by a hash of the weights.

Layout: ``<root>/<weights digest>/<kind>/model.{onnx,xml,bin}`` with root = env TRAILNAV_CACHE or
``~/.cache/trailnav``. Entries are written to a temporary folder and renamed into place, so a killed export
never leaves a half-written model that a later run would trust.

The cache is bounded: after a new entry is written, the least recently used weights' entries are removed until
the whole cache is under ``TRAILNAV_CACHE_MAX_MB`` (default 2048 MB; every training run's weights get their own
ONNX and IR, ~50-130 MB each). A hit marks its entry as used.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Callable


def cache_root() -> Path:
    env = os.environ.get("TRAILNAV_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "trailnav"


DEFAULT_MAX_MB = 2048


UNLIMITED = 2**63 - 1


def cache_limit_bytes() -> int:
    from ..errors import BadInputError

    raw = os.environ.get("TRAILNAV_CACHE_MAX_MB", str(DEFAULT_MAX_MB))
    try:
        mb = float(raw)
    except ValueError:
        mb = float("nan")
    if mb == float("inf"):  # "no limit" (int(inf) is an OverflowError)
        return UNLIMITED
    if not (mb >= 0):  # NaN and negative sizes
        raise BadInputError(f"TRAILNAV_CACHE_MAX_MB={raw!r} is not a number of megabytes >= 0 (inf: no limit)")
    return int(mb * 1024 * 1024)


def _size(folder: Path) -> int:
    return sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())


def prune(root: str | Path, max_bytes: int, keep: str | None = None) -> list[Path]:
    """Remove the least recently used digest folders until ``root`` holds at most ``max_bytes`` (never ``keep``,
    the digest just used). Returns what was removed."""
    root = Path(root)
    entries = [d for d in root.iterdir() if d.is_dir() and not d.name.startswith(".")] if root.is_dir() else []
    sizes = {d: _size(d) for d in entries}
    total = sum(sizes.values())
    removed = []
    for d in sorted(entries, key=lambda d: d.stat().st_mtime):
        if total <= max_bytes:
            break
        if d.name == keep:
            continue
        shutil.rmtree(d, ignore_errors=True)
        total -= sizes[d]
        removed.append(d)
    return removed


_USED: contextvars.ContextVar[list | None] = contextvars.ContextVar("trailnav_cache_used", default=None)


@contextlib.contextmanager
def tracking():
    """Collects the cache entries (DIGEST/KIND folders) used inside the block, so that a runtime that cannot
    read one can have exactly that entry rebuilt, not every conversion of the weights."""
    used: list[Path] = []
    token = _USED.set(used)
    try:
        yield used
    finally:
        _USED.reset(token)


def note_used(entry: Path) -> None:
    used = _USED.get()
    if used is not None and entry not in used:
        used.append(entry)


STALE_BUILD_S = 6 * 3600  # a build (an int8 quantization included) takes minutes; older temp folders are a kill's


def _remove_stale_builds(folder: Path, kind: str) -> None:
    """A build killed outright leaves its temporary folder (an IR of tens of MB); the next build removes those
    of its kind that no build can still be writing."""
    now = time.time()
    for d in folder.glob(f".{kind}-*"):
        try:
            if d.is_dir() and now - d.stat().st_mtime > STALE_BUILD_S:
                shutil.rmtree(d, ignore_errors=True)
        except OSError:
            pass


def cached(digest: str, kind: str, filename: str, build: Callable[[Path], None],
           root: str | Path | None = None) -> Path:
    """The path of ``filename`` in the cache entry (digest, kind); ``build(folder)`` creates it if absent."""
    base = Path(root or cache_root())
    entry = base / digest / kind
    target = entry / filename
    note_used(entry)
    if target.is_file():
        os.utime(entry.parent)  # used now: the last to be pruned
        return target
    limit = cache_limit_bytes()  # a bad setting fails before the (slow) conversion, not after it
    entry.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale_builds(entry.parent, kind)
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
    os.utime(entry.parent)
    prune(base, limit, keep=digest)
    return target
