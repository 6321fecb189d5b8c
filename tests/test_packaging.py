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


_WITHOUT = """
import importlib.machinery, sys
blocked = {blocked!r}
class Missing:  # importing the module fails as a missing one does (find_spec still finds a stand-in spec)
    def create_module(self, spec):
        raise ModuleNotFoundError(f"No module named {{spec.name!r}}", name=spec.name)
    def exec_module(self, module):
        pass
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in blocked:
            return importlib.machinery.ModuleSpec(name, Missing())
sys.meta_path.insert(0, Block())
{body}
"""


def _run_without(blocked, body):
    code = _WITHOUT.format(blocked=tuple(blocked), body=body)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)


def test_train_and_tune_without_their_extras_name_them():
    """Without the rl extra pdilc-train --help crashed (its imports needed SB3), and the tuner crashed at its first
    search without optuna (an install trial): --help works, a run is refused in one line naming the extra."""
    out = _run_without(["stable_baselines3", "torch", "sb3_contrib"], (
        "from pdilc_gym.agents import train\n"
        "try:\n    train.main(['--help'])\nexcept SystemExit as e:\n    print('HELP', e.code)\n"
        "print('RUN', train.main(['--timesteps', '64']))"))
    assert out.returncode == 0, out.stderr
    assert "HELP 0" in out.stdout and "RUN 2" in out.stdout and "--timesteps" in out.stdout
    assert ("error: training needs the rl extra (stable_baselines3 is not installed): pip install 'pdilc-gym[rl]'"
            in out.stderr) and out.stderr.count("\n") == 1
    out = _run_without(["optuna"], (
        "from pdilc_gym.baselines import tune\n"
        "print('RUN', tune.main(['--space', 'fixed', '--n-trials', '2', '--contours', 'sector', '--laws', 'pdilc', "
        "'--out', '/nonexistent-dir-for-the-test/t.json']))"))
    assert "RUN 2" in out.stdout, out.stderr
    assert "the tuner needs the tune extra (optuna): pip install 'pdilc-gym[tune]'" in out.stderr


def test_gymnasium_minimum_has_the_vector_api_the_package_uses():
    """gymnasium>=1.0 was declared, but 1.0 has no gymnasium.vector.AutoresetMode (make_vec failed there)."""
    import gymnasium.vector
    import tomllib

    text = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    deps = tomllib.loads(text)["project"]["dependencies"]
    assert "gymnasium>=1.1" in deps and hasattr(gymnasium.vector, "AutoresetMode")
