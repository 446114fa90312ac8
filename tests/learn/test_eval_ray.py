"""`eval --ray`: the frames predicted in Ray tasks (a real local Ray cluster of 2 CPUs) give the numbers a local
evaluation gives, an unreadable image counted once."""

import pytest
from learn_data import make_idsia, make_lateral

from trailnav.deploy.weights import default_model_path, load_for_inference
from trailnav.learn.evaluate import evaluate_model

pytestmark = pytest.mark.slow


def test_an_evaluation_on_ray_is_the_local_one(tmp_path, ray_local):
    idsia, lateral = make_idsia(tmp_path / "idsia", n=8), make_lateral(tmp_path / "lateral", n=8)
    broken = next(idsia.rglob("*.jpg"))
    broken.write_bytes(b"not a jpeg")
    weights = str(default_model_path())
    model, _ = load_for_inference(weights, None)
    data = [str(idsia), str(lateral)]
    local = evaluate_model(model, data, batch_size=2, workers=0)
    # batch size 2: 32 frames a task, so the 72 frames are three tasks
    on_ray = evaluate_model(model, data, batch_size=2, ray="local", ray_model={"weights": weights})
    assert local["bad_images"] == on_ray["bad_images"] == 1
    for head in ("vo", "lo"):
        a, b = local[head], on_ray[head]
        assert a["n"] == b["n"] > 20 and a["confusion"] == b["confusion"] and a["accuracy"] == b["accuracy"]
        assert abs(a["mean_max_prob"] - b["mean_max_prob"]) <= 1e-4 and abs(a["ece"] - b["ece"]) <= 1e-3
