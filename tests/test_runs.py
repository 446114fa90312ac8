"""Run-folder helpers: an output path that cannot be written fails before the work, in one line."""

import pytest

from trailnav.errors import TrailnavError
from trailnav.runs import check_output_file


def test_a_writable_path_passes_and_nothing_is_left_behind(tmp_path):
    out = tmp_path / "new" / "plot.png"
    assert check_output_file(out, (".png",)) == out
    assert out.parent.is_dir() and not out.exists()
    out.write_bytes(b"old")
    check_output_file(out, (".png",))
    assert out.read_bytes() == b"old"  # an existing file is opened for append, not truncated


@pytest.mark.parametrize("name,msg", [
    ("adir", "is a folder"),
    ("plot.xyz", r"expected a \.png file"),
    ("afile/plot.png", "cannot create the folder"),
])
def test_paths_that_cannot_hold_the_result(tmp_path, name, msg):
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("x")
    target = tmp_path / name if name != "adir" else tmp_path / "adir"
    with pytest.raises(TrailnavError, match=msg):
        check_output_file(target, (".png",) if name != "adir" else ())


def test_a_run_knows_whether_the_process_that_made_it_still_runs(tmp_path):
    import json
    import os
    import subprocess
    import sys

    from trailnav.runs import process_alive, process_identity, start_run

    me = json.loads((start_run(tmp_path / "r", "test", {}) / "run.json").read_text())["process"]
    assert me == process_identity() and process_alive(me)
    if me["pid_start"] is not None:  # Linux: a pid reused by a later process is not the run's
        assert not process_alive({**me, "pid_start": me["pid_start"] - 1})
    assert not process_alive({**me, "host": "another-machine"})
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    assert not process_alive({**me, "pid": gone.pid, "pid_start": None})
    assert not process_alive(None) and not process_alive({"host": me["host"], "pid": "x"})
    assert os.getpid() == me["pid"]


def test_records_are_read_back_or_named_in_one_line_when_torn(tmp_path):
    from trailnav.errors import BadInputError
    from trailnav.runs import read_json, write_json

    assert read_json(tmp_path / "none.json", {"x": 1}) == {"x": 1}
    write_json(tmp_path / "a.json", {"steps": 3})
    assert read_json(tmp_path / "a.json") == {"steps": 3}
    assert not list(tmp_path.glob(".a.json.tmp*"))  # durable and atomic: no temporary left
    (tmp_path / "torn.json").write_bytes(b"")  # what a power cut can leave of a file renamed into place
    with pytest.raises(BadInputError, match=r"torn.json: unreadable .*empty or corrupt"):
        read_json(tmp_path / "torn.json")
