import pytest
from learn_data import make_idsia, make_lateral


@pytest.fixture
def idsia_dir(tmp_path):
    return make_idsia(tmp_path / "idsia")


@pytest.fixture
def lateral_dir(tmp_path):
    return make_lateral(tmp_path / "lateral")

