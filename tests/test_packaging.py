"""The package as users install it: a non-editable wheel in a fresh venv, run from another folder.

The steps are `.ci/wheel-check`'s (loaded here as a module): the wheel is built
from a copy of the checkout with ``pip wheel --no-deps --no-build-isolation``,
installed into a fresh venv that reuses this interpreter's installed
dependencies, and run from an empty folder without ``PYTHONPATH``. About 20 s
(marker ``packaging``: ``-m "not packaging"`` leaves these out). The full
``python -m studies.compare --quick`` from the installed wheel (about a
minute) is ``.ci/wheel-check`` itself, or ``-m slow`` here.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import re
import shutil
from pathlib import Path

import pytest

pytestmark = pytest.mark.packaging

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / ".ci" / "wheel-check"


def _wheel_check():
    """`.ci/wheel-check` as a module (its file name has no .py suffix)."""
    loader = importlib.machinery.SourceFileLoader("wheel_check", str(SCRIPT))
    spec = importlib.util.spec_from_loader("wheel_check", loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def wc():
    pytest.importorskip("setuptools")  # --no-build-isolation builds with this interpreter's setuptools
    return _wheel_check()


@pytest.fixture(scope="module")
def built(wc, tmp_path_factory):
    work = tmp_path_factory.mktemp("wheel")
    return work, wc.build_wheel(ROOT, work)


@pytest.fixture(scope="module")
def installed(wc, built):
    work, wheel = built
    return wc.make_venv(work, wheel)


def test_the_wheel_installs_the_library_packages_with_their_data(wc, built):
    work, wheel = built
    found = wc.check_wheel(wheel, ROOT)
    assert found["top_level"] == ["identification", "learned", "observers", "studies", "vsadyn"]
    shipped = [p for g in wc.PACKAGE_DATA for p in ROOT.glob(g)]
    assert len(list((ROOT / "studies" / "scenarios").glob("*.json"))) >= 2 and found["package_data"] == len(shipped)


def test_the_installed_package_runs_from_another_folder(wc, built, installed):
    work, _ = built
    elsewhere = work / "elsewhere"
    elsewhere.mkdir(exist_ok=True)
    report = wc.smoke(installed, elsewhere, ROOT)
    assert sorted(report["packages"]) == sorted(wc.TOP_LEVEL)
    assert all(str(work / "venv") in where for where in report["packages"].values())
    assert report["scenarios"] == len(list((ROOT / "studies" / "scenarios").glob("*.json")))


def test_the_check_refuses_a_wheel_without_the_scenarios_or_with_examples(wc, tmp_path):
    """The layout this project had before: ``examples*`` installed, the scenarios not package data."""
    src = tmp_path / "before"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(*wc.NOT_SOURCE))
    text = (src / "pyproject.toml").read_text()
    text = re.sub(r"(?ms)^\[tool\.setuptools\]\n.*?(?=^\[tool\.setuptools\.dynamic\])",
                  '[tool.setuptools]\npackages = { find = { include = ["vsadyn*", "observers*", "learned*", '
                  '"identification*", "studies*", "examples*"] } }\n\n', text)
    text = re.sub(r'(?m)^"studies" = \["scenarios/\*\.json"\]\n', "", text)
    (src / "pyproject.toml").write_text(text)
    wheel = wc.build_wheel(src, tmp_path / "work")
    with pytest.raises(wc.CheckFailed, match=r"got \['examples', .*would be installed as top-level modules.*"
                                             r"missing \d+ of \d+ files: \['studies/scenarios/"):
        wc.check_wheel(wheel, src)


@pytest.mark.slow
def test_the_installed_package_runs_the_quick_comparison(wc, built, installed):
    work, _ = built
    elsewhere = work / "elsewhere"
    elsewhere.mkdir(exist_ok=True)
    out = wc.quick_compare(installed, elsewhere, ())
    assert out["compare_wall_s"] > 0
