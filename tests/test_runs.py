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
