"""A flight's run folder: one flight per folder, a killed flight's files kept aside, never mixed with the next.

Light on imports (no simulator), so a companion computer's `fly --connect` uses it too.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..errors import TrailnavError
from ..runs import live_owner

DEMO_OUT = Path("runs/demo")
# what a flight writes into its run folder: simulated (SimFlight.run, write_reports) or real (fly --connect)
FLIGHT_OUTPUTS = ("run.json", "summary.json", "events.json", "trace.csv", "topdown.png", "onboard.mp4", "flight.mcap",
                  "flight.jsonl")


def prepare_flight_folder(out: Path, replace: bool = False) -> Path:
    """Make ``out`` ready for one flight, in one line if it cannot be, before the world is built: a finished
    flight there is refused (``replace``: removed, as the demo's own folder is on every `make demo`); what an
    unfinished one left (a killed run) is moved to ``killed-<time>/`` inside it, so no earlier video or log lies
    beside the new summary and a crash's log (``trailnav log recover``) is not lost."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise TrailnavError(f"{out}: is a file; --out names a folder")
    summary = out / "summary.json"
    if summary.is_file() and not (replace and _made_by_demo(out)):
        raise TrailnavError(f"{out}: already holds a flight (summary.json); choose another --out or remove it")
    owner = None if summary.is_file() else live_owner(out)  # no summary yet: killed, or still flying?
    if owner is not None:
        raise TrailnavError(f"{out}: a flight is running there now (process {owner.get('pid')}); wait for it "
                            "or choose another --out")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with open(out / ".write-test", "wb"):  # really write: permission bits say nothing to root, /sys refuses
            pass
        (out / ".write-test").unlink()
        left = [out / n for n in FLIGHT_OUTPUTS if (out / n).is_file()]
        if left and not summary.is_file() and [f.name for f in left] != ["run.json"]:
            _keep_killed(out, left)  # (a run.json alone: a flight that failed before it flew, nothing to keep)
        for name in FLIGHT_OUTPUTS:
            (out / name).unlink(missing_ok=True)
    except OSError as e:
        raise TrailnavError(f"{out}: cannot write the run folder ({e.strerror or e})") from None
    return out


def _keep_killed(out: Path, files: list[Path]) -> None:
    """Move a killed flight's files into ``out/killed-<time of its last write>/``, with a one-line warning."""
    import warnings

    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(max(f.stat().st_mtime for f in files)))
    dest = out / f"killed-{stamp}"
    k = 1
    while dest.exists():
        k += 1
        dest = out / f"killed-{stamp}-{k}"
    dest.mkdir()
    for f in files:
        f.replace(dest / f.name)
    warnings.warn(f"{out} held a killed flight's files ({', '.join(f.name for f in files)}): moved to {dest}"
                  + (f"; `trailnav log recover {dest / 'flight.mcap'}` rescues its log"
                     if (dest / "flight.mcap").is_file() else ""))


def _made_by_demo(out: Path) -> bool:
    """Whether the finished flight in ``out`` is a demo's, which the next demo may replace (the default runs/demo
    always: its flights from before this mark were demos too); never a `fly` or `experiment long` flight."""
    try:
        return json.loads((out / "summary.json").read_text()).get("made_by") == "demo" or \
            out.resolve() == DEMO_OUT.resolve()
    except (OSError, ValueError, AttributeError):
        return False
