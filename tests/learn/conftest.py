import importlib.util
from pathlib import Path

import pytest
from learn_data import make_idsia, make_lateral


@pytest.fixture
def idsia_dir(tmp_path):
    return make_idsia(tmp_path / "idsia")


@pytest.fixture
def lateral_dir(tmp_path):
    return make_lateral(tmp_path / "lateral")


SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


def _script(name: str):
    """A file of scripts/ (not a package) imported as a module, as the model card's rules run it."""
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def choice_rule():
    return _script("choice_rule")


@pytest.fixture(scope="module")
def mirror_rule():
    return _script("mirror_rule")


@pytest.fixture(scope="module")
def yaw_confound():
    return _script("yaw_confound")


@pytest.fixture(scope="module")
def label_noise_probe():
    return _script("label_noise_probe")


@pytest.fixture(scope="module")
def layer4_probe():
    return _script("layer4_probe")
