"""`trailnav data import-video`: real mp4 files (written with imageio's FFmpeg) into the layouts training reads."""

import json

import imageio.v2 as iio
import numpy as np
import pytest
from typer.testing import CliRunner

from trailnav.cli import app
from trailnav.errors import BadInputError
from trailnav.images import read_image
from trailnav.learn import datasets as D
from trailnav.learn.video_import import MANIFEST, ImportSettings, import_videos

BAR = 20  # frame i shows a white bar at columns 10 i .. 10 i + BAR on black


def _video(path, frames=23, size=(320, 180), start=0):
    w = iio.get_writer(str(path), fps=10, macro_block_size=1)
    for i in range(frames):
        f = np.zeros((size[1], size[0], 3), np.uint8)
        f[:, 10 * (i + start):10 * (i + start) + BAR] = 255
        w.append_data(f)
    w.close()
    return path


def _killed_import(monkeypatch, video, out, settings, at_frame):
    """An import killed (Ctrl-C) while writing its ``at_frame``-th frame."""
    from trailnav.learn import video_import as VI

    real, calls = VI.write_bytes_atomic, []

    def dies(path, data):
        calls.append(path)
        if len(calls) == at_frame:
            raise KeyboardInterrupt
        real(path, data)

    monkeypatch.setattr(VI, "write_bytes_atomic", dies)
    with pytest.raises(KeyboardInterrupt):
        import_videos([video], out, settings, progress=False)
    monkeypatch.undo()


def _bar_column(rgb):
    return int(np.argmax(rgb.mean(axis=(0, 2)) > 128))


def test_frames_land_in_the_layouts_training_reads_with_their_labels(tmp_path):
    a, b = _video(tmp_path / "a.mp4"), _video(tmp_path / "b.mp4", frames=12, size=(640, 360))
    out = tmp_path / "ds"
    r = import_videos([a], out, ImportSettings(trail=3, label="rc", every=5), progress=False)
    assert r["frames"] == 5  # frames 0, 5, 10, 15, 20 of 23
    import_videos([b], out, ImportSettings(trail=3, label="left"), progress=False)
    import_videos([a], out, ImportSettings(trail=4, label="centre_lc", max_frames=2), progress=False)
    samples = D.scan(out)
    by = {(s.trail, s.vo, s.lo) for s in samples}
    assert by == {("003", 2, -1), ("003", -1, 0), ("004", 0, 1)}
    assert len(samples) == 5 + 12 + 2
    idsia = sorted((s for s in samples if s.vo == 2), key=lambda s: s.frame)
    assert [s.frame for s in idsia] == [0, 5, 10, 15, 20]
    for s in idsia:  # each file holds the video frame its name says, at the network's input size
        img = read_image(s.path)
        assert img.shape == (180, 320, 3) and abs(_bar_column(img) - 10 * s.frame) <= 2
    lateral = [s for s in samples if s.lo == 0]
    assert read_image(lateral[0].path).shape == (180, 320, 3)  # 640x360 shrunk to 320x180
    record = json.loads((out / MANIFEST).read_text())["imports"]
    assert [(x["trail"], x["label"], x["frames"]) for x in record] == [(3, "rc", 5), (3, "left", 12),
                                                                         (4, "centre_lc", 2)]
    assert record[0]["video_frames_read"] == 23  # every frame is decoded, every fifth kept


def test_a_rerun_keeps_what_is_there_and_refuses_other_settings_or_labels(tmp_path):
    a = _video(tmp_path / "a.mp4")
    out = tmp_path / "ds"
    s = ImportSettings(trail=1, label="sc", every=4)
    import_videos([a], out, s, progress=False)
    first = sorted(out.rglob("*.jpg"))
    first[1].unlink()  # as if the first import had been killed before this frame
    stamps = {p: p.stat().st_mtime_ns for p in first if p.exists()}
    r = import_videos([a], out, s, progress=False)["imports"][0]
    assert (r["frames_written"], r["frames_kept"]) == (1, len(first) - 1)
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())
    assert len(json.loads((out / MANIFEST).read_text())["imports"]) == 1  # one record per folder
    with pytest.raises(BadInputError, match="already imported to 001/videos/sc/a.mp4.frames with"):
        import_videos([a], out, ImportSettings(trail=1, label="sc", every=2), progress=False)
    with pytest.raises(BadInputError, match=r"already imported as 'sc' of trail 001 \(.*\); one camera, one label"):
        import_videos([a], out, ImportSettings(trail=1, label="lc", every=4), progress=False)


def test_bad_videos_and_settings_are_one_line_errors_before_anything_is_written(tmp_path):
    good, bad = _video(tmp_path / "good.mp4"), tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00" * 2000)
    out = tmp_path / "ds"
    with pytest.raises(BadInputError, match="bad.mp4: cannot open as a video"):
        import_videos([good, bad], out, ImportSettings(trail=1, label="lc"), progress=False)
    assert not list(out.rglob("*.jpg")) and not (out / MANIFEST).exists()
    with pytest.raises(BadInputError, match="no such video file"):
        import_videos([tmp_path / "none.mp4"], out, ImportSettings(trail=1, label="lc"), progress=False)
    for kw, msg in ((dict(trail=0), "--trail must be 1-999"), (dict(label="up"), "--label 'up'"),
                    (dict(every=0), "--every"), (dict(max_frames=0), "--max-frames")):
        with pytest.raises(BadInputError, match=msg):
            import_videos([good], out, ImportSettings(**{"trail": 1, "label": "lc", **kw}), progress=False)
    (tmp_path / "f").write_text("x")
    with pytest.raises(BadInputError, match="is a file; --out names a folder"):
        import_videos([good], tmp_path / "f", ImportSettings(trail=1, label="lc"), progress=False)
    (out / MANIFEST).parent.mkdir(parents=True, exist_ok=True)
    (out / MANIFEST).write_text("{not json")
    with pytest.raises(BadInputError, match="unreadable import record"):
        import_videos([good], out, ImportSettings(trail=1, label="lc"), progress=False)


def test_cli_imports_native_size_and_spells_center_either_way(tmp_path):
    a = _video(tmp_path / "a.mp4", frames=6, size=(200, 150))
    out = tmp_path / "ds"
    r = CliRunner().invoke(app, ["data", "import-video", str(a), "--out", str(out), "--trail", "7", "--label",
                                 "Center", "--size", "native"])
    assert r.exit_code == 0, r.output
    assert "6 frames in" in r.output and "(6 written, 0 already there)" in r.output
    frames = sorted((out / "007" / "lateral" / "centre" / "a.mp4.frames").glob("*.jpg"))
    assert len(frames) == 6 and read_image(frames[0]).shape == (150, 200, 3)
    assert {s.lo for s in D.scan(out)} == {1}


def test_videos_of_one_name_never_share_a_folder(tmp_path):
    (tmp_path / "cam1").mkdir()
    (tmp_path / "cam2").mkdir()
    a, b = _video(tmp_path / "cam1" / "GOPR0001.MP4", frames=4), _video(tmp_path / "cam2" / "GOPR0001.MP4", frames=5)
    out = tmp_path / "ds"
    with pytest.raises(BadInputError, match="GOPR0001.MP4: two videos of one name"):
        import_videos([a, b], out, ImportSettings(trail=1, label="lc"), progress=False)
    import_videos([a], out, ImportSettings(trail=1, label="lc"), progress=False)
    with pytest.raises(BadInputError, match="holds the frames of another video of the same name"):
        import_videos([b], out, ImportSettings(trail=1, label="lc"), progress=False)
    import_videos([b], out, ImportSettings(trail=2, label="lc"), progress=False)  # another trail: its own folder
    assert len(D.scan(out)) == 9


def test_a_moved_video_resumes_and_one_that_decodes_nothing_leaves_no_record(tmp_path, monkeypatch):
    from trailnav.learn import video_import as VI

    (tmp_path / "sd").mkdir()
    a = _video(tmp_path / "sd" / "GOPR0002.MP4")
    out = tmp_path / "ds"
    _killed_import(monkeypatch, a, out, ImportSettings(trail=1, label="rc"), at_frame=3)
    assert VI.incomplete_imports(out) == ["001/videos/rc/GOPR0002.MP4.frames"]
    r = CliRunner().invoke(app, ["data", "inspect", str(out)])  # what train prints too (prepare_data)
    assert r.exit_code == 0 and "GOPR0002.MP4.frames: its import did not finish" in r.output
    (tmp_path / "disk").mkdir()
    moved = a.rename(tmp_path / "disk" / "GOPR0002.MP4")  # the card, mounted elsewhere: the same video
    r = import_videos([moved], out, ImportSettings(trail=1, label="rc"), progress=False)["imports"][0]
    assert (r["frames_kept"], r["frames_written"], r["video"]) == (2, 21, str(moved.resolve()))
    assert VI.incomplete_imports(out) == []
    # a video that opens (its index is whole) but whose frames are cut off decodes nothing: no trace of it stays
    fast = tmp_path / "fast.mp4"
    w = iio.get_writer(str(fast), fps=10, macro_block_size=1, output_params=["-movflags", "+faststart"])
    for i in range(30):
        w.append_data(np.full((180, 320, 3), 8 * i, np.uint8))
    w.close()
    data = fast.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[:data.find(b"mdat") + 40])
    with pytest.raises(BadInputError, match="cut.mp4: no frame could be decoded"):
        import_videos([cut], out, ImportSettings(trail=2, label="lc"), progress=False)
    assert not (out / "002").exists() or not list((out / "002").rglob("*.frames"))
    assert all(rec["folder"] != "002/videos/lc/cut.mp4.frames" for rec in json.loads((out / MANIFEST).read_text())["imports"])
    with pytest.raises(BadInputError, match="no frame could be decoded"):  # not "already imported as 'lc'"
        import_videos([cut], out, ImportSettings(trail=2, label="sc"), progress=False)


def test_a_killed_import_is_recorded_so_other_settings_cannot_mix_into_it(tmp_path, monkeypatch):
    a = _video(tmp_path / "a.mp4")
    out = tmp_path / "ds"
    _killed_import(monkeypatch, a, out, ImportSettings(trail=1, label="sc"), at_frame=4)
    (rec,) = json.loads((out / MANIFEST).read_text())["imports"]
    assert rec["complete"] is False and len(list(out.rglob("*.jpg"))) == 3
    with pytest.raises(BadInputError, match="already imported to 001/videos/sc/a.mp4.frames with"):
        import_videos([a], out, ImportSettings(trail=1, label="sc", size=(160, 90)), progress=False)
    r = import_videos([a], out, ImportSettings(trail=1, label="sc"), progress=False)["imports"][0]
    assert r["complete"] and (r["frames_kept"], r["frames_written"]) == (3, 20)
    assert {read_image(p).shape for p in out.rglob("*.jpg")} == {(180, 320, 3)}


def test_imports_of_several_cameras_side_by_side_keep_every_record(tmp_path, monkeypatch):
    import threading
    import time

    from trailnav.learn import video_import as VI

    read = VI._read_manifest

    def slow_read(out):  # widen the read-modify-write window, so that only the lock keeps every record
        manifest = read(out)
        time.sleep(0.02)
        return manifest

    monkeypatch.setattr(VI, "_read_manifest", slow_read)
    out = tmp_path / "ds"
    # three cameras, three different videos (identical files would be one camera under three labels)
    vids = {lab: _video(tmp_path / f"{lab}.mp4", frames=15, start=k) for k, lab in enumerate(("lc", "sc", "rc"))}
    errors = []

    def run(lab):
        try:
            import_videos([vids[lab]], out, ImportSettings(trail=1, label=lab), progress=False)
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=run, args=(lab,)) for lab in vids]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    record = json.loads((out / MANIFEST).read_text())["imports"]
    assert sorted((r["label"], r["frames"], r["complete"]) for r in record) == [("lc", 15, True), ("rc", 15, True),
                                                                                 ("sc", 15, True)]
    assert D.summary(D.scan(out))["vo"] == {0: 15, 1: 15, 2: 15}


def test_one_video_imported_under_two_labels_side_by_side_is_refused_once(tmp_path, monkeypatch):
    import threading
    import time

    from trailnav.learn import video_import as VI

    real = VI.write_bytes_atomic

    def slow_write(path, data):  # the first import is still before its frames when the second one checks
        time.sleep(0.03)
        real(path, data)

    monkeypatch.setattr(VI, "write_bytes_atomic", slow_write)
    v, out, errors = _video(tmp_path / "cam.mp4", frames=12), tmp_path / "ds", []

    def run(lab):
        try:
            import_videos([v], out, ImportSettings(trail=1, label=lab), progress=False)
        except BadInputError as e:
            errors.append(str(e))

    threads = [threading.Thread(target=run, args=(lab,)) for lab in ("lc", "rc")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(errors) == 1 and "one camera, one label" in errors[0]
    (rec,) = json.loads((out / MANIFEST).read_text())["imports"]
    assert rec["complete"] and rec["frames"] == 12 and "owner" not in rec


def test_a_record_without_frames_binds_only_while_its_import_process_lives(tmp_path, monkeypatch):
    import subprocess
    import sys

    v, out = _video(tmp_path / "cam.mp4", frames=6), tmp_path / "ds"
    _killed_import(monkeypatch, v, out, ImportSettings(trail=1, label="lc"), at_frame=1)  # killed before a frame
    manifest = json.loads((out / MANIFEST).read_text())
    (rec,) = manifest["imports"]
    assert rec["complete"] is False and "owner" not in rec  # stopped in this process: no longer held
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        rec["owner"] = {**_owner_of_this_host(), "pid": live.pid}
        (out / MANIFEST).write_text(json.dumps(manifest))
        with pytest.raises(BadInputError, match=r"as 'lc' of trail 001 .*\(being imported now\); one camera"):
            import_videos([v], out, ImportSettings(trail=1, label="rc"), progress=False)
    finally:
        live.kill()
        live.wait()
    # the same record once its process is gone (a killed import that wrote nothing) binds nothing
    r = import_videos([v], out, ImportSettings(trail=1, label="rc"), progress=False)["imports"][0]
    assert r["complete"] and r["label"] == "rc" and r["frames"] == 6


def _owner_of_this_host():
    import socket

    return {"host": socket.gethostname(), "call": "another"}


def test_inspect_tells_a_running_import_from_a_killed_one(tmp_path, monkeypatch):
    import subprocess
    import sys

    v, out = _video(tmp_path / "cam.mp4", frames=6), tmp_path / "ds"
    _killed_import(monkeypatch, v, out, ImportSettings(trail=1, label="sc"), at_frame=3)  # 2 frames written
    r = CliRunner().invoke(app, ["data", "inspect", str(out)])
    assert "cam.mp4.frames: its import did not finish" in r.output
    manifest = json.loads((out / MANIFEST).read_text())
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        manifest["imports"][0]["owner"] = {**_owner_of_this_host(), "pid": live.pid}
        (out / MANIFEST).write_text(json.dumps(manifest))
        r = CliRunner().invoke(app, ["data", "inspect", str(out)])
        assert "cam.mp4.frames: is being imported now" in r.output and "did not finish" not in r.output
    finally:
        live.kill()
        live.wait()
