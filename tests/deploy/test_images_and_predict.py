"""Reading images (one clear error per bad file) and `trailnav predict` on the real redtail photos."""

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from trailnav import nets
from trailnav.deploy.weights import save_weights
from trailnav.errors import BadInputError
from trailnav.images import read_image

from shared_data import shared_path


@pytest.fixture(scope="module")
def photos():
    """redtail's real test photos (../shared/realdata/redtail_tests)."""
    return sorted(shared_path("realdata/redtail_tests", "rot_l.jpg").glob("*.jpg"))


def test_read_image_is_rgb(tmp_path):
    bgr = np.zeros((5, 7, 3), np.uint8)
    bgr[..., 2] = 200  # red in OpenCV's BGR
    cv2.imwrite(str(tmp_path / "r.png"), bgr)
    rgb = read_image(tmp_path / "r.png")
    assert rgb.shape == (5, 7, 3) and rgb.dtype == np.uint8
    assert (rgb[..., 0] == 200).all() and (rgb[..., 1:] == 0).all()


def test_read_image_converts_grey_and_alpha(tmp_path):
    cv2.imwrite(str(tmp_path / "g.png"), np.full((4, 4), 9, np.uint8))
    cv2.imwrite(str(tmp_path / "a.png"), np.full((4, 4, 4), 9, np.uint8))
    assert read_image(tmp_path / "g.png").shape == (4, 4, 3)
    assert read_image(tmp_path / "a.png").shape == (4, 4, 3)


def _truncated_jpeg(tmp_path):
    cv2.imwrite(str(tmp_path / "full.jpg"), np.random.default_rng(0).integers(0, 255, (64, 64, 3), np.uint8))
    data = (tmp_path / "full.jpg").read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) // 2])
    return tmp_path / "cut.jpg"


def test_read_image_errors(tmp_path):
    (tmp_path / "empty.jpg").write_bytes(b"")
    (tmp_path / "junk.png").write_bytes(b"this is not an image")
    cases = {tmp_path / "missing.jpg": "no such file", tmp_path: "is a directory",
             tmp_path / "empty.jpg": "empty file", tmp_path / "junk.png": "OpenCV can.t decode|can decode",
             _truncated_jpeg(tmp_path): "truncated JPEG"}
    for path, msg in cases.items():
        with pytest.raises(BadInputError, match=msg) as e:
            read_image(path)
        assert str(e.value).startswith(str(path))


def _damaged_jpegs(tmp_path):
    """JPEGs libjpeg decodes past their damage (garbage or grey where it is), with a line on the C stderr."""
    ok, buf = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 255, (90, 160, 3)).astype(np.uint8))
    data = buf.tobytes()
    (tmp_path / "junk_before_eoi.jpg").write_bytes(data[:-2] + b"\x12\x34\x56" + data[-2:])
    mid = bytearray(data)
    mid[len(mid) // 2:len(mid) // 2 + 2] = b"\xff\xd3"  # a restart marker in the middle of the scan
    (tmp_path / "bad_marker.jpg").write_bytes(bytes(mid))
    return [tmp_path / "junk_before_eoi.jpg", tmp_path / "bad_marker.jpg"]


def test_a_jpeg_decoded_past_its_damage_is_an_error_and_libjpeg_says_nothing(tmp_path, capfd):
    from trailnav.images import decode_bgr
    from trailnav.learn.datasets import decode_image

    for path in _damaged_jpegs(tmp_path):
        assert cv2.imdecode(np.fromfile(str(path), np.uint8), cv2.IMREAD_COLOR) is not None  # OpenCV: "fine"
        capfd.readouterr()
        with pytest.raises(BadInputError, match=r"damaged JPEG \(.+\)") as e:
            read_image(path)
        assert str(e.value).startswith(str(path))
        assert decode_image(path) is None  # training skips and counts it
        assert capfd.readouterr().err == ""  # libjpeg's own line no longer comes before ours
    ok, buf = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))
    img, complaint = decode_bgr(buf.tobytes())  # a sound one: decoded, no complaint
    assert img.shape == (8, 8, 3) and complaint is None


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("m") / "tn.safetensors"
    return save_weights(path, nets.build("trailnet", seed=0), "trailnet", provenance={"source": "random-init"},
                        dtype="float16")


def _predict(*args):
    return subprocess.run([sys.executable, "-m", "trailnav", "predict", *map(str, args)],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_predict_real_photos_json_and_per_file_errors(model_file, photos, tmp_path):
    bad = tmp_path / "corrupt.jpg"
    bad.write_bytes(b"\xff\xd8\xff\xe0 not really a jpeg")
    missing = tmp_path / "missing.png"
    r = _predict(*photos[:2], bad, *photos[2:], missing, "--model", model_file, "--json")
    assert r.returncode == 1
    rows = [json.loads(line) for line in r.stdout.splitlines()]
    assert [row["image"] for row in rows] == [str(p) for p in (*photos[:2], bad, *photos[2:], missing)]
    good = [row for row in rows if "error" not in row]
    assert len(good) == len(photos)
    for row in good:  # values need redtail's trained weights: only check they are two distributions
        for head in ("vo", "lo"):
            assert len(row[head]) == 3 and abs(sum(row[head]) - 1) < 1e-4 and min(row[head]) >= 0
    assert len({tuple(row["vo"]) for row in good}) == len(good)  # different photos, different outputs
    assert f"{bad}:" in r.stderr and f"{missing}: no such file" in r.stderr


def test_predict_files_in_process_and_encodings(model_file, photos, tmp_path):
    from trailnav.deploy.backends import create_backend
    from trailnav.deploy.predict import format_result, predict_files

    be = create_backend("torch-fp32", model_file)
    res = predict_files(be, [photos[0], photos[0].with_name("absent.jpg")])
    assert res[0].error is None and "no such file" in res[1].error
    folder = predict_files(be, [photos[0].parent])  # a folder: its images, in name order
    assert [r.image for r in folder] == [str(p) for p in sorted(photos[0].parent.glob("*")) if p.suffix in
                                         (".jpg", ".png")]
    assert np.allclose(folder[[r.image for r in folder].index(str(photos[0]))].estimate.raw, res[0].estimate.raw)
    (tmp_path / "notes.txt").write_text("no images here")
    (tmp_path / "._hidden.jpg").write_bytes(b"AppleDouble")  # a macOS resource fork: not an image of the folder
    assert "a folder without images (.jpg, .jpeg, .png, .bmp, .webp)" in predict_files(be, [tmp_path])[0].error
    for suffix in (".bmp", ".webp"):  # what predict reads when named, it finds in a folder too
        cv2.imwrite(str(tmp_path / f"photo{suffix}"), cv2.imread(str(photos[0])))
    found = predict_files(be, [tmp_path])
    assert [Path(r.image).name for r in found] == ["photo.bmp", "photo.webp"] and all(r.error is None for r in found)
    assert np.allclose(found[0].estimate.raw, res[0].estimate.raw, atol=1e-6)  # bmp is lossless
    assert format_result(res[0]).startswith(photos[0].name + ": orientation L ")
    bgr = cv2.imread(str(photos[0]))  # the same photo as a bgr8 frame gives the same answer (as redtail's test)
    assert np.allclose(be.predict(bgr, "bgr8").raw, res[0].estimate.raw, atol=1e-6)
    bgra = cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA)
    assert np.allclose(be.predict(bgra, "bgra8").raw, res[0].estimate.raw, atol=1e-6)


@pytest.mark.slow
def test_predict_without_a_model_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setenv("TRAILNAV_MODEL", str(tmp_path / "none.safetensors"))
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((8, 8, 3), np.uint8))
    r = _predict(tmp_path / "a.png")
    assert r.returncode == 1 and "no trained model" in r.stderr and "Traceback" not in r.stderr


def test_calibration_frames_skip_an_unreadable_image_and_say_so(tmp_path, capsys):
    from trailnav.deploy.export import load_calibration_frames

    for k in range(3):
        cv2.imwrite(str(tmp_path / f"f{k}.jpg"), np.full((180, 320, 3), 40 * k, np.uint8))
    (tmp_path / "f9.jpg").write_bytes(b"not a jpeg")  # one bad frame used to abort the whole export
    x = load_calibration_frames(tmp_path)
    assert x.shape == (3, 3, 180, 320)
    assert "skipped 1 unreadable calibration image(s) of 4" in capsys.readouterr().err
    for k in range(3):
        (tmp_path / f"f{k}.jpg").write_bytes(b"junk")
    with pytest.raises(BadInputError, match="none of the 4 calibration images could be read"):
        load_calibration_frames(tmp_path)
