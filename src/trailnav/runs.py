"""A run is a folder: config, seed, code version and what the run wrote, so a report can be regenerated."""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

from . import __version__
from .errors import BadInputError, TrailnavError


def code_version() -> str:
    """The package version plus the git commit (and '+dirty') when run from a checkout."""
    here = Path(__file__).resolve().parent
    if not (here.parents[1] / "pyproject.toml").is_file():  # installed from a wheel: any git repo around is not ours
        return __version__
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True, text=True,
                             timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        sha, dirty = "", ""
    return f"{__version__}+{sha}{'.dirty' if dirty else ''}" if sha else __version__


def _start_ticks(pid: int) -> int | None:
    """When process ``pid`` started (clock ticks since boot, /proc/PID/stat field 22), or None where unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return int(stat[stat.rindex(")") + 2:].split()[19])  # after "pid (comm) ": state is field 3
    except (OSError, ValueError, IndexError):
        return None


def process_identity() -> dict:
    """Who this process is, for a record another process reads to ask "is it still running?"."""
    import socket

    return {"host": socket.gethostname(), "pid": os.getpid(), "pid_start": _start_ticks(os.getpid())}


def process_alive(identity) -> bool:
    """Whether the process a ``process_identity()`` names still runs: on this host, its pid alive, and (where the
    system says) started when it did, so a pid reused by another process does not count."""
    import socket

    if not isinstance(identity, dict) or identity.get("host") != socket.gethostname():
        return False
    try:
        pid = int(identity.get("pid"))
        os.kill(pid, 0)
    except PermissionError:
        pass  # alive, another user's
    except (OSError, TypeError, ValueError, OverflowError):
        return False
    started, now = identity.get("pid_start"), _start_ticks(pid)
    return started is None or now is None or started == now


def live_owner(out: str | Path) -> dict | None:
    """The identity of another live process that owns the run folder ``out`` (its run.json's ``process``), or
    None: no run.json, an unreadable one, a process gone, or this process or its parent (a DDP worker's)."""
    try:
        owner = json.loads((Path(out) / "run.json").read_text()).get("process")
    except (OSError, ValueError, AttributeError):
        return None
    if process_alive(owner) and owner.get("pid") not in (os.getpid(), os.getppid()):
        return owner
    return None


def start_run(out: str | Path, kind: str, config: dict[str, Any], seed: int | None = None) -> Path:
    """Create (or reuse) the run folder and write ``run.json`` describing it."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {
        "kind": kind,
        "config": config,
        "seed": seed,
        "code_version": code_version(),
        "started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "processor": platform.processor() or platform.machine()},
        "process": process_identity(),  # so that another command can tell a running run from a killed one
    }
    write_json(out / "run.json", meta)
    return out


def read_json(path: str | Path, missing: Any = None) -> Any:
    """A JSON record, ``missing`` if there is none, or a one-line error for an empty or corrupt one."""
    p = Path(path)
    if not p.is_file():
        return missing
    try:
        return json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise BadInputError(f"{p}: unreadable ({type(e).__name__}: empty or corrupt; a kill or power cut while "
                            "it was written?); move it away to start that part again") from None


def write_json(path: str | Path, data: Any) -> None:
    """Write JSON atomically (temp file + rename), so a kill never leaves half a file, and durably: a record
    (summary, run.json) written just before a power cut is there after it, not an empty file."""
    write_bytes_atomic(path, (json.dumps(data, indent=2, default=str) + "\n").encode(), durable=True)


def csv_text(rows: list[dict], columns: list[str] | None = None) -> str:
    """A table as CSV text: ``columns`` (default: every key of the rows, in the order they first appear)."""
    import csv
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns or list(dict.fromkeys(k for r in rows for k in r)),
                       extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def write_bytes_atomic(path: str | Path, data: bytes, durable: bool = False) -> None:
    """Write through a temporary file of this process and a rename, so that a kill never leaves half a file
    under ``path`` and two writers never share a temporary file. ``durable``: fsync the file and its folder
    too, so that a power cut cannot leave it empty or missing (ext4 may otherwise; costs a few ms)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            if durable:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    if durable:
        fsync_dir(path.parent)


def fsync_dir(folder: str | Path) -> None:
    """Make a rename in ``folder`` durable (best effort: some file systems refuse to open a folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def check_output_file(path: str | Path, suffixes: tuple[str, ...] = ()) -> Path:
    """Fail now, in one line, if ``path`` cannot be written (a folder, an unwritable place, a type we do not write),
    rather than after the minutes of work whose result it was to hold. Creates the parent folder."""
    path = Path(path)
    if path.is_dir():
        raise TrailnavError(f"{path}: is a folder; give a file name")
    if suffixes and path.suffix.lower() not in suffixes:
        raise TrailnavError(f"{path}: expected a {' or '.join(suffixes)} file")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise TrailnavError(f"{path.parent}: cannot create the folder ({e.strerror or e})") from None
    existed = path.exists()
    try:  # really open it: permission bits say nothing to root, and /sys or a full disk refuse anyway
        with open(path, "ab"):
            pass
    except OSError as e:
        raise TrailnavError(f"{path}: cannot be written ({e.strerror or e})") from None
    if not existed:
        path.unlink()
    return path
