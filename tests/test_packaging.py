"""What the distribution installs: only the ``pdilc_gym`` package (no generic top-level names such as
``agents``, ``baselines`` or ``benchmarks``), with a console script for every command."""

from __future__ import annotations

import configparser
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = {"pdilc-gym", "pdilc-score", "pdilc-reproduce", "pdilc-tune", "pdilc-train", "pdilc-evaluate",
           "pdilc-benchmark"}


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> zipfile.ZipFile:
    try:
        from importlib.metadata import version

        major = int(version("setuptools").split(".")[0])
    except Exception:  # noqa: BLE001 - no usable setuptools in this environment
        major = 0
    if major < 77:  # pyproject.toml's build-system requirement (SPDX license string)
        pytest.skip("building the wheel here needs setuptools >= 77 in this environment (pyproject's build-system)")
    src = tmp_path_factory.mktemp("src")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for name in ("pdilc_gym", "baselines", "agents", "benchmarks"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                           "-w", str(out), str(src)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    (path,) = out.glob("pdilc_gym-*.whl")
    return zipfile.ZipFile(path)


def test_only_pdilc_gym_is_installed(wheel):
    top = {n.split("/")[0] for n in wheel.namelist()}
    top = {t for t in top if not t.endswith(".dist-info")}
    assert top == {"pdilc_gym"}
    names = set(wheel.namelist())
    for module in ("pdilc_gym/baselines/score/cli.py", "pdilc_gym/baselines/reproduce/cli.py",
                   "pdilc_gym/agents/train.py", "pdilc_gym/benchmarks/run.py", "pdilc_gym/baselines/data/tuned_gains.json",
                   "pdilc_gym/agents/hyperparams/ppo.yml", "pdilc_gym/agents/hyperparams/sac.yml",
                   "pdilc_gym/agents/hyperparams/td3.yml",
                   "pdilc_gym/contours/segments/line.py", "pdilc_gym/laws/pdilc.py", "pdilc_gym/envs/stage_env.py"):
        assert module in names, module


def test_a_console_script_for_every_command(wheel):
    (ep,) = [n for n in wheel.namelist() if n.endswith(".dist-info/entry_points.txt")]
    cfg = configparser.ConfigParser()
    cfg.read_string(wheel.read(ep).decode())
    scripts = dict(cfg["console_scripts"])
    assert set(scripts) == SCRIPTS
    assert all(target.startswith("pdilc_gym.") for target in scripts.values())


def _project_scripts() -> dict[str, str]:
    import tomllib

    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_a_console_script_names_itself_in_its_usage(name, monkeypatch, capsys):
    import importlib

    from pdilc_gym import _argparse

    target = _project_scripts()[name]
    if _argparse.console_scripts().get(name) != target.partition(":")[0]:
        pytest.skip("the installed metadata is not this pyproject's (pip install -e . to refresh it)")
    module, _, func = target.partition(":")
    main = getattr(importlib.import_module(module), func)
    for argv0, prog in ((f"/venv/bin/{name}", name), ("/usr/bin/python3", None)):
        monkeypatch.setattr(sys, "argv", [argv0, "--help"])
        with pytest.raises(SystemExit) as exc:
            main(["--help"])
        usage = capsys.readouterr().out
        assert exc.value.code == 0
        if prog is not None:
            assert usage.startswith(f"usage: {prog} ["), usage[:80]
        else:
            assert usage.startswith("usage: python -m pdilc_gym"), usage[:80]
