"""`pip install .` (not editable) gives a working trailnav: the wheel carries the shipped model as package data, and
the installed package finds it without the checkout."""

import hashlib
import os
import shutil
import subprocess
import sys
import zipfile

import pytest

from trailnav.deploy import weights

pytestmark = pytest.mark.slow


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    if not weights.SHIPPED_MODEL.is_file():
        pytest.skip("no shipped model (models/trailnet.safetensors)")
    import setuptools  # noqa: F401  (the [test] extra installs it: --no-build-isolation builds offline)
    # Build from a copy of what a wheel is made of, so that pip's in-tree build/ and egg-info stay out of the checkout.
    root, src = tmp_path_factory.mktemp("checkout"), weights.REPO_ROOT
    shutil.copytree(src / "src", root / "src", symlinks=True,
                    ignore=shutil.ignore_patterns("*.egg-info", "__pycache__"))
    shutil.copytree(src / "models", root / "models")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(src / name, root / name)
    out = tmp_path_factory.mktemp("wheelhouse")
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(root), "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(out)], check=True, capture_output=True, timeout=300)
    (whl,) = out.glob("trailnav-*.whl")
    return whl


def test_the_wheel_carries_the_shipped_model_and_its_card(wheel):
    with zipfile.ZipFile(wheel) as z:
        shipped = z.read("trailnav/models/trailnet.safetensors")
        card = z.read("trailnav/models/trailnet.md").decode()
    assert _sha256(shipped) == _sha256(weights.SHIPPED_MODEL.read_bytes())
    assert card.startswith("# Model card")
    if weights.SHIPPED_DETECTOR.is_file():  # the object detector and its card travel the same way
        with zipfile.ZipFile(wheel) as z:
            assert _sha256(z.read("trailnav/models/detector.safetensors")) == \
                _sha256(weights.SHIPPED_DETECTOR.read_bytes())
            assert z.read("trailnav/models/detector.md").decode().startswith("# Model card")


def test_an_installed_wheel_finds_its_model_without_the_checkout(wheel, tmp_path):
    # Installed inside someone else's git repository (a venv in a project folder), as drone builders do.
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-C", str(tmp_path)]
    subprocess.run(git + ["init", "-q"], check=True)
    subprocess.run(git + ["commit", "-q", "--allow-empty", "-m", "their project"], check=True)
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
                   check=True, capture_output=True, timeout=300)
    env = {k: v for k, v in os.environ.items() if k != "TRAILNAV_MODEL"}
    env["PYTHONPATH"] = str(site)  # ahead of the editable install in this venv's site-packages
    code = ("import trailnav.deploy.weights as w; from trailnav.deploy.weights import default_model_path, "
            "load_weights; from trailnav.runs import code_version; p = default_model_path(); m, meta = load_weights(p); "
            "print(w.__file__); print(p); print(meta['arch']); print(code_version())")
    lines = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, check=True, capture_output=True,
                           text=True, timeout=300).stdout.split()
    module_file, model_path, arch, version = lines[-4:]
    assert module_file.startswith(str(site)) and model_path.startswith(str(site))
    assert _sha256(open(model_path, "rb").read()) == _sha256(weights.SHIPPED_MODEL.read_bytes())
    assert arch == "trailnet"
    assert "+" not in version  # the package's version alone, not the surrounding repository's commit
