"""Where the tests find the project's shared data (redtail's photos, the IDSIA file lists).

The data is not in the repository: it lives in a ``shared/`` folder beside the clone (``<repo>/../shared``), as CI
lays it out. A test that needs it calls ``shared_path``. When the data is missing, a developer's run skips the
test with the reason; a CI run (environment variable ``CI`` set, as every CI service sets it) fails it instead,
so a CI job without the data cannot pass by skipping the tests that look at real images.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_ROOT = REPO_ROOT.parent / "shared"


def in_ci() -> bool:
    """True when the environment variable CI is set to anything but an explicit no ('', 0, false, no, off)."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no", "off")


def shared_path(relative: str, *needed: str, optional: bool = False) -> Path | None:
    """``<repo>/../shared/<relative>``, checked to exist and to hold the files named in ``needed``.

    Missing: under CI the calling test fails; otherwise it skips, or with ``optional=True`` (for a test that
    runs without the data but covers more with it) this returns None and the test goes on.
    """
    path = SHARED_ROOT / relative
    absent = [str(path)] if not path.exists() else [str(path / n) for n in needed if not (path / n).exists()]
    if not absent:
        return path
    shown = ", ".join(absent[:3]) + (f" and {len(absent) - 3} more" if len(absent) > 3 else "")
    if in_ci():
        pytest.fail(f"shared test data missing under CI: {shown} (CI must provide shared/ beside the clone, "
                    f"at {SHARED_ROOT})", pytrace=False)
    if optional:
        return None
    pytest.skip(f"shared test data not present: {shown}")
