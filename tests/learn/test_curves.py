"""RUN_DIR/curves.png from metrics.csv."""

import cv2
import numpy as np

from trailnav.learn import train as T
from trailnav.learn.curves import _running_mean, plot_curves


def _metrics(path, rows):
    path.write_text("epoch,step,train/loss,train/acc_lo,val/loss,val/acc_lo\n"
                    + "".join(",".join(map(str, r)) + "\n" for r in rows))
    return path


def test_curves_plot_training_and_validation_and_skip_what_is_not_a_number(tmp_path):
    rows = [(0, s, 2.0 - s / 100, 0.3 + s / 200, "", "") for s in range(1, 100)]
    rows += [(0, 99, "", "", 1.2, 0.7), (1, 150, "nan", "x", "", ""), (1, 199, "", "", 0.9, 0.8)]
    out = plot_curves(_metrics(tmp_path / "metrics.csv", rows), tmp_path / "curves.png", title="run")
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > 300 and img.shape[1] > 1000
    assert img.std() > 10  # something was drawn, not a blank canvas
    assert not list(tmp_path.glob(".*tmp*"))
    assert plot_curves(_metrics(tmp_path / "empty.csv", []), tmp_path / "e.png") is None


def test_running_mean_is_a_trailing_mean_from_the_first_value():
    v = np.array([1.0, 3.0, 5.0, 7.0])
    assert np.allclose(_running_mean(v, 2), [1.0, 2.0, 4.0, 6.0])
    assert np.allclose(_running_mean(v, 10), np.cumsum(v) / np.arange(1, 5))


def test_a_plot_that_fails_only_warns(tmp_path, monkeypatch, capsys):
    (tmp_path / "logs" / "attempt0").mkdir(parents=True)
    _metrics(tmp_path / "logs" / "attempt0" / "metrics.csv", [(0, 1, 1.0, 0.5, "", "")])

    def broken(*a, **k):
        raise RuntimeError("no fonts")

    monkeypatch.setattr("trailnav.learn.curves.plot_curves", broken)
    T.refresh_metrics(tmp_path)
    assert (tmp_path / "metrics.csv").is_file() and not (tmp_path / "curves.png").exists()
    assert "could not draw" in capsys.readouterr().out


def test_logs_of_older_run_folders_merge_with_new_ones_in_order(tmp_path):
    """Run folders written by older versions name each attempt's log session<N>; a resume there adds attempt<N>,
    and metrics.csv keeps every row in attempt order."""
    from trailnav.learn.train import merge_metrics

    for name, step in (("session0", 0), ("session1", 1), ("attempt2", 2), ("attempt10", 10)):
        (tmp_path / "logs" / name).mkdir(parents=True)
        _metrics(tmp_path / "logs" / name / "metrics.csv", [(0, step, 1.0, 0.5, "", "")])
    rows = (tmp_path / "metrics.csv").read_text().splitlines() if merge_metrics(tmp_path) else []
    assert [r.split(",")[1] for r in rows[1:]] == ["0", "1", "2", "10"]
