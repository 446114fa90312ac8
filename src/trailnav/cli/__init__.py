"""The ``trailnav`` command: a thin typer app (parse, call, print). Commands live in sibling modules."""

from __future__ import annotations

import importlib
import os
import pkgutil
import sys

from ..errors import Interrupted, TrailnavError
from ._app import app

# Headless rendering by default (MuJoCo needs a GL platform; EGL works without a display).
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
# Idle OpenMP threads sleep instead of spinning (torch is not imported yet, so this still takes effect), so that
# they leave the cores to the renderer and the other threads on a machine with few cores. An explicit setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

for _mod in sorted(m.name for m in pkgutil.iter_modules(__path__)):
    if not _mod.startswith("_"):
        importlib.import_module(f"{__name__}.{_mod}")


def _one_line_warnings() -> None:
    """Our own warnings as one ``warning:`` line, like our errors (Python's format adds the file, the line
    number and the source line, which say nothing to a user); other libraries' keep Python's format."""
    import warnings

    python_format = warnings.formatwarning
    ours = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

    def formatwarning(message, category, filename, lineno, line=None):
        if os.path.abspath(filename).startswith(ours + os.sep):
            return f"warning: {message}\n"
        return python_format(message, category, filename, lineno, line)

    warnings.formatwarning = formatwarning


def main() -> None:
    _one_line_warnings()
    try:
        app()
    except Interrupted as e:  # what was done is saved; the status says which signal stopped it
        print(f"interrupted: {e}", file=sys.stderr)
        sys.exit(e.exit_code)
    except TrailnavError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(1)
    except OSError as e:  # the file system's word (unwritable, full, a folder where a file goes): one line too
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        hint = " (a file where a folder goes)" if isinstance(e, (FileExistsError, NotADirectoryError)) else ""
        print(f"error: {where}{e.strerror or e}{hint}", file=sys.stderr)
        sys.exit(1)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(130)
