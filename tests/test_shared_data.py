"""tests/shared_data.py: shared data is found beside the clone; missing data skips a developer's run and fails CI."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import shared_data
from shared_data import shared_path

TESTS = Path(__file__).resolve().parent


@pytest.fixture
def fake_shared(tmp_path, monkeypatch):
    root = tmp_path / "shared"
    (root / "realdata" / "photos").mkdir(parents=True)
    (root / "realdata" / "photos" / "a.jpg").write_bytes(b"x")
    monkeypatch.setattr(shared_data, "SHARED_ROOT", root)
    return root


def test_shared_data_lies_beside_the_repository():
    assert (shared_data.REPO_ROOT / "pyproject.toml").is_file()
    assert shared_data.SHARED_ROOT == shared_data.REPO_ROOT.parent / "shared"


def test_present_data_is_returned(fake_shared):
    assert shared_path("realdata/photos", "a.jpg") == fake_shared / "realdata" / "photos"
    assert shared_path("realdata/photos", optional=True) == fake_shared / "realdata" / "photos"


@pytest.mark.parametrize("relative,needed", [("realdata/absent", ()), ("realdata/photos", ("a.jpg", "b.jpg"))])
def test_missing_data_skips_outside_ci(fake_shared, monkeypatch, relative, needed):
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="shared test data not present") as e:
        shared_path(relative, *needed)
    missing = "absent" if relative.endswith("absent") else "b.jpg"
    assert missing in str(e.value) and "a.jpg" not in str(e.value)
    assert shared_path(relative, *needed, optional=True) is None


@pytest.mark.parametrize("value", ["true", "1", "yes"])
@pytest.mark.parametrize("relative,needed", [("realdata/absent", ()), ("realdata/photos", ("b.jpg",))])
def test_missing_data_fails_under_ci(fake_shared, monkeypatch, value, relative, needed):
    monkeypatch.setenv("CI", value)
    for optional in (False, True):  # optional data is required under CI too
        with pytest.raises(pytest.fail.Exception, match="shared test data missing under CI"):
            shared_path(relative, *needed, optional=optional)


@pytest.mark.parametrize("value", ["", "0", "false", "False"])
def test_ci_set_to_no_is_not_ci(fake_shared, monkeypatch, value):
    monkeypatch.setenv("CI", value)
    with pytest.raises(pytest.skip.Exception):
        shared_path("realdata/absent")


@pytest.mark.slow
def test_a_pytest_run_reports_missing_data_as_failed_under_ci_and_skipped_without(tmp_path):
    """The whole path through pytest: the test's outcome, and the run's exit status, that CI sees."""
    (tmp_path / "test_needs_data.py").write_text(
        "from shared_data import shared_path\n\n"
        "def test_needs_data():\n"
        "    shared_path('realdata/no-such-folder-anywhere')\n")
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    env["PYTHONPATH"] = str(TESTS)

    def run(**extra):
        return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider",
                               "test_needs_data.py"], cwd=tmp_path, env={**env, **extra}, capture_output=True,
                              text=True, timeout=120)

    local = run()
    assert local.returncode == 0 and "1 skipped" in local.stdout, local.stdout
    ci = run(CI="true")
    assert ci.returncode == 1 and "1 failed" in ci.stdout, ci.stdout
    assert "shared test data missing under CI" in ci.stdout


def test_no_test_names_an_absolute_machine_path():
    """Tests run from any clone: data is found through shared_path, never at a fixed absolute folder."""
    pattern = re.compile(r"""["'](/work|/home|/root|/mnt|/data)/""")
    offenders = [f"{p.relative_to(TESTS)}:{i}" for p in sorted(TESTS.rglob("*.py")) if p.name != Path(__file__).name
                 for i, line in enumerate(p.read_text().splitlines(), 1) if pattern.search(line)]
    assert not offenders, offenders
