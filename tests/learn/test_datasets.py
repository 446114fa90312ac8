"""Dataset layouts, labels of every IDSIA naming scheme, balancing counts, bad data."""

from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from trailnav.errors import BadInputError
from trailnav.learn import datasets as D
from trailnav.learn.loss import IGNORE

from learn_data import make_idsia, make_lateral, trail_image, write_frames
from shared_data import shared_path


def test_every_published_idsia_path_parses_to_its_label():
    seen_styles = Counter()
    for lst in sorted(shared_path("realdata/idsia_filelists", "train.txt", "val.txt", "test.txt").glob("*.txt")):
        for line in lst.read_text().splitlines():
            path, label = line.split()
            trail, cls, video, frame = D.parse_idsia_path(path)
            assert trail == path.split("/")[0]
            assert frame >= 0
            if trail == "013":  # 013/videos/01/frames/frame0000.jpg: no class in the path
                assert cls is None
            else:
                assert cls == int(label), path
            seen_styles[trail] += 1
    assert set(seen_styles) >= {f"{i:03d}" for i in range(1, 15)}


def test_frame_numbers_are_numeric():
    assert D.frame_number("frame12.jpg") == 12
    assert D.frame_number("00000001.jpg") == 1
    assert D.frame_number("frame0001048.jpg") == 1048
    names = ["frame10.jpg", "frame2.jpg", "frame1.jpg"]
    assert sorted(names, key=D.frame_number) == ["frame1.jpg", "frame2.jpg", "frame10.jpg"]


def test_scan_reads_every_naming_scheme_with_the_right_class(tmp_path):
    root = tmp_path / "data"
    gopro = lambda k: f"{k + 1:08d}.jpg"  # noqa: E731
    write_frames(root / "001/videos/lc/GOPR0006.MP4.frames", 2, 0, name=gopro)
    write_frames(root / "001/videos/sc/GP010006.MP4.frames", 2, 1, name=gopro)
    write_frames(root / "003/videos/rc/20131019_133839.mp4.frames", 2, 2, name=gopro)
    write_frames(root / "005/videos/lc/26804209.frames", 12, 0)
    write_frames(root / "000/videos/sc/center1.mp4.frames", 2, 1, name=gopro)
    write_frames(root / "014/videos/05/videos/sc/26804209.frames", 2, 1, name=lambda k: f"frame{k:07d}.jpg")
    write_frames(root / "013/videos/01/frames", 2, 2, name=lambda k: f"frame{k:04d}.jpg")
    filelist = {"013/videos/01/frames/frame0000.jpg": 2, "013/videos/01/frames/frame0001.jpg": 2}
    samples = D.scan(root, filelist=filelist)
    got = {(s.trail, s.vo) for s in samples}
    assert got == {("001", 0), ("001", 1), ("003", 2), ("005", 0), ("000", 1), ("014", 1), ("013", 2)}
    assert all(s.lo == IGNORE and s.rig == "idsia" for s in samples)
    frames_005 = [s.frame for s in samples if s.trail == "005"]
    assert frames_005 == list(range(12))  # numeric order: frame2 before frame10
    # without the list, 013 is left out (not guessed)
    assert "013" not in {s.trail for s in D.scan(root)}


def test_only_unlabelled_images_is_a_clear_error(tmp_path):
    write_frames(tmp_path / "013/videos/01/frames", 2, 2)
    with pytest.raises(BadInputError, match="none labelled"):
        D.scan(tmp_path)


def test_read_filelist_and_bad_lines(tmp_path):
    good = tmp_path / "l.txt"
    good.write_text("013/videos/01/frames/frame0000.jpg 2\n\n001/videos/lc/x.jpg 0\n")
    assert D.read_filelist(good) == {"013/videos/01/frames/frame0000.jpg": 2, "001/videos/lc/x.jpg": 0}
    bad = tmp_path / "b.txt"
    bad.write_text("001/videos/lc/x.jpg left\n")
    with pytest.raises(BadInputError, match="b.txt:1"):
        D.read_filelist(bad)


def test_lateral_and_nine_layouts(tmp_path):
    make_lateral(tmp_path / "d", trails=("001",), n=2)
    write_frames(tmp_path / "d/002/nine/right_lc/x.frames", 2, 0)
    write_frames(tmp_path / "d/002/nine/centre_sc/x.frames", 2, 1)
    (tmp_path / "d/002/nine/centre_sc/x.frames/._frame0.jpg").write_bytes(b"AppleDouble")  # macOS: not a frame
    s = D.scan(tmp_path / "d")
    assert Counter((x.rig, x.vo, x.lo) for x in s) == {
        ("lateral", IGNORE, 0): 2, ("lateral", IGNORE, 1): 2, ("lateral", IGNORE, 2): 2,
        ("nine", 0, 2): 2, ("nine", 1, 1): 2}
    assert {x.trail for x in D.scan(tmp_path / "d", rigs=["lateral"])} == {"001"}
    # a single trail folder works as a root too
    assert len(D.scan(tmp_path / "d" / "001")) == 6


def test_trail_filter_and_splits(idsia_dir):
    assert {s.trail for s in D.scan(idsia_dir, trails=["002"])} == {"002"}
    assert D.resolve_split("paper", "train") == ("001", "002", "004", "007", "009")
    assert D.resolve_split("redtail", "train") == ("001", "002", "004", "005", "006", "007", "009")
    assert D.resolve_split("paper", "test") == D.resolve_split("redtail", "test") == ("003", "008", "010")
    with pytest.raises(BadInputError, match="no labelled images for trails"):
        D.scan(idsia_dir, trails=["003"])


@pytest.mark.parametrize("make", ["empty", "missing", "unknown_class", "not_a_layout"])
def test_bad_folders_fail_before_training(tmp_path, make):
    root = tmp_path / "d"
    root.mkdir()
    if make == "empty":
        with pytest.raises(BadInputError, match="no trail folders"):
            D.scan(root)
        with pytest.raises(BadInputError, match="no such data folder"):
            D.scan(tmp_path / "nope")
    elif make == "missing":  # rc frames missing: inconsistent for stage vo
        write_frames(root / "001/videos/lc/a.frames", 2, 0)
        write_frames(root / "001/videos/sc/a.frames", 2, 1)
        with pytest.raises(BadInputError, match="inconsistent vo labels: no right"):
            D.check_for_stage(D.scan(root), ["vo"])
        with pytest.raises(BadInputError, match="no lo labels"):
            D.check_for_stage(D.scan(root), ["lo"])
    elif make == "unknown_class":
        write_frames(root / "001/lateral/up/a.frames", 1, 0)
        with pytest.raises(BadInputError, match="'up' is not left/centre/right"):
            D.scan(root)
    else:
        write_frames(root / "001/videos/lc/a.frames", 1, 0)
        write_frames(root / "001/junk/a.frames", 1, 0)
        with pytest.raises(BadInputError, match="unknown layout folder 'junk'"):
            D.scan(root)


def _fake(trail, vo, n):
    return [D.Sample(Path(f"/x/{trail}/{vo}/{i}.jpg"), vo, IGNORE, trail, "idsia", "v", i) for i in range(n)]


def test_undersampling_takes_centred_windows_and_equal_counts():
    s = _fake("001", 0, 10) + _fake("001", 1, 6) + _fake("001", 2, 8) + _fake("002", 0, 4) + _fake("002", 1, 5) \
        + _fake("002", 2, 7)
    out = D.balance(s, "undersample")
    c = Counter((x.trail, x.vo) for x in out)
    assert set(c.values()) == {4} and len(c) == 6
    # trail 001 lc has 10 frames, n_min 6 -> window starts at 2; the first 4 of it are frames 2..5
    assert [x.frame for x in out if x.trail == "001" and x.vo == 0] == [2, 3, 4, 5]
    # trail 002 rc: 7 frames, n_min 4 -> start 1
    assert [x.frame for x in out if x.trail == "002" and x.vo == 2] == [1, 2, 3, 4]
    capped = D.balance(s, "undersample", max_items=12)
    assert Counter((x.trail, x.vo) for x in capped) == {(t, v): 2 for t in ("001", "002") for v in range(3)}


def test_oversampling_repeats_short_lists_cyclically():
    s = _fake("001", 0, 10) + _fake("001", 1, 3) + _fake("001", 2, 8)
    out = D.balance(s, "oversample")
    c = Counter(x.vo for x in out)
    assert c == {0: 10, 1: 10, 2: 10}
    assert [x.frame for x in out if x.vo == 1] == [0, 1, 2] * 3 + [0]
    assert Counter(x.vo for x in D.balance(s, "oversample", max_items=15)) == {0: 5, 1: 5, 2: 5}


def test_spec_dataset_script_check_seven_trails_21000():
    s = []
    for i, t in enumerate(("001", "002", "004", "005", "006", "007", "009")):
        for vo in range(3):
            s += _fake(t, vo, 1200 + 100 * i + 37 * vo)
    out = D.balance(s, "undersample", max_items=21000)
    c = Counter((x.trail, x.vo) for x in out)
    assert len(out) <= 21000 and set(c.values()) == {1000}


def test_corrupt_images_are_marked_and_dropped(tmp_path):
    ok = write_frames(tmp_path / "001/videos/lc/a.frames", 2, 0)
    data = ok[0].read_bytes()
    trunc = tmp_path / "001/videos/lc/a.frames/frame7.jpg"
    trunc.write_bytes(data[: len(data) // 2])
    garbage = tmp_path / "001/videos/lc/a.frames/frame8.jpg"
    garbage.write_bytes(b"not a jpeg at all" * 10)
    empty = tmp_path / "001/videos/lc/a.frames/frame9.png"
    empty.write_bytes(b"")
    for p in (trunc, garbage, empty, tmp_path / "missing.jpg"):
        assert D.decode_image(p) is None
    assert D.decode_image(ok[0]).shape == (54, 96, 3)
    samples = D.scan(tmp_path)
    assert len(samples) == 5
    ds = D.FrameDataset(samples)
    batch = D.collate([ds[i] for i in range(len(ds))])
    assert batch["image"].shape == (2, 3, 180, 320)
    assert batch["bad"].numel() == 3
    assert {samples[i].path.name for i in batch["bad"].tolist()} == {"frame7.jpg", "frame8.jpg", "frame9.png"}


def test_loader_gives_redtail_preprocessed_bgr(tmp_path):
    img = trail_image(0)
    p = tmp_path / "x.png"
    cv2.imwrite(str(p), img)  # png: lossless, so the comparison is exact
    x = D.load_network_input(p)
    want = cv2.resize(img.astype(np.float32), (320, 180), interpolation=cv2.INTER_CUBIC).transpose(2, 0, 1)
    assert x.shape == (3, 180, 320) and np.allclose(x, want)
    assert isinstance(torch.from_numpy(x), torch.Tensor)


def test_two_dataset_folders_with_the_same_trail_numbers_are_different_trails(tmp_path):
    from learn_data import make_idsia
    from trailnav.learn import datasets as D

    a = make_idsia(tmp_path / "set_a", trails=("001",), n=4)
    b = make_idsia(tmp_path / "set_b", trails=("001",), n=2, seed=9)
    found = D.scan_many([a, b])
    assert {s.trail for s in found} == {"set_a/001", "set_b/001"}
    kept = D.balance(found, "undersample")
    from collections import Counter
    assert Counter(s.trail for s in kept) == {"set_a/001": 6, "set_b/001": 6}  # equal counts per trail and class
    assert {s.trail for s in D.scan_many([a])} == {"001"}  # one folder: IDSIA trail names unchanged


def test_geometry_comes_from_labels_csv_only_when_asked(tmp_path):
    from learn_data import write_geometry_labels

    root = make_lateral(tmp_path / "lat", trails=("001", "002"), n=2)
    write_geometry_labels(root)
    plain = D.scan(root)
    assert all(s.geometry is None for s in plain)
    got = D.scan(root, geometry=True)
    by_class = {s.lo: s.geometry[0] for s in got}
    assert by_class == {0: 0.5, 1: 0.0, 2: -0.5}
    assert {round(s.geometry[1], 4) for s in got} <= {-0.02, -0.01, 0.0, 0.01, 0.02}
    batch = D.collate([D.FrameDataset(got)[i] for i in range(3)])
    assert batch["geometry"].shape == (3, 2) and torch.isfinite(batch["geometry"]).all()
    # a folder without labels.csv (real footage) has no geometry: NaN in the batch, not an error
    (root / "002/labels.csv").unlink()
    mixed = D.scan(root, geometry=True)
    assert sum(s.geometry is None for s in mixed) == 6 and sum(s.geometry is not None for s in mixed) == 6
    nan_batch = D.collate([D.FrameDataset([s for s in mixed if s.geometry is None])[0]])
    assert torch.isnan(nan_batch["geometry"]).all()
    # a malformed one is a one-line error before any training
    (root / "001/labels.csv").write_text("path,yaw_error_rad,lateral_offset_m,pitch\n001/x.jpg,abc,0.1,0.2\n")
    with pytest.raises(BadInputError, match="unreadable number"):
        D.scan(root, geometry=True)
    (root / "001/labels.csv").write_text("path,offset\n001/x.jpg,0.1\n")
    with pytest.raises(BadInputError, match="no column"):
        D.scan(root, geometry=True)
