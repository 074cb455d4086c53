"""The package as users install it: a wheel that works from any folder, and its entry points.

The wheel test builds a wheel from this checkout, installs it into a fresh virtualenv
and runs `rollout`, a tiny `train`, `sweep --quick`, `analyze` on that sweep's rows,
the PettingZoo env and `python -m crs_mujoco` from a folder outside the repository. The fresh virtualenv sees
the test environment's site-packages through a `.pth` line, so that the heavy
dependencies (torch, MuJoCo) are not installed twice; crs_mujoco itself comes from the
wheel alone (the test checks where it is imported from, and that every dependency the
wheel declares is installed at a version it accepts).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

import crs_mujoco
from crs_mujoco import resources

ROOT = Path(__file__).resolve().parent.parent
DEPENDENCY_CHECK = """
from importlib.metadata import PackageNotFoundError, requires, version
from packaging.requirements import Requirement
bad = []
for text in requires("crs-mujoco"):
    req = Requirement(text)
    if req.marker is not None and not req.marker.evaluate({"extra": ""}):
        continue
    try:
        found = version(req.name)
    except PackageNotFoundError:
        bad.append(f"{req}: missing")
        continue
    if not req.specifier.contains(found, prereleases=True):
        bad.append(f"{req}: {found} installed")
print(bad)
raise SystemExit(1 if bad else 0)
"""


def test_every_package_of_the_source_tree_is_listed_for_the_wheel():
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(setuptools["packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for p in (ROOT / "crs_mujoco").rglob("__init__.py")
    }
    assert found <= listed, f"packages missing from pyproject.toml: {sorted(found - listed)}"
    # the top-level folders mapped into the package: the data folders and the analysis
    mapped = setuptools["package-dir"]
    assert mapped == {
        "crs_mujoco.models": "models",
        "crs_mujoco.presets": "train",
        "crs_mujoco.layouts": "foxglove",
        "crs_mujoco.analysis": "analysis",
    }
    assert listed - found == set(mapped), sorted(listed - found)
    # the analysis has no sub-package that the list would miss, and its results stay out
    assert not [p for p in (ROOT / "analysis").rglob("__init__.py") if p.parent.name != "analysis"]
    assert "crs_mujoco.analysis" not in setuptools["package-data"]


def test_the_data_files_are_found_and_typed_marker_ships():
    assert (resources.models_dir() / "arena.xml").is_file()
    assert {"paper", "smoke", "walled", "delay"} <= {
        p.stem for p in resources.presets_dir().glob("*.toml")
    }
    assert resources.layout_path().is_file()
    assert (Path(crs_mujoco.__file__).parent / "py.typed").is_file()
    with pytest.raises(ValueError, match="unknown data kind 'maps'"):
        resources.folder("maps")


def test_version_and_module_entry_point():
    out = subprocess.run(
        [sys.executable, "-m", "crs_mujoco", "--version"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == f"crs-mujoco {crs_mujoco.__version__}"
    from importlib.metadata import version

    assert crs_mujoco.__version__ == version("crs-mujoco")


@pytest.mark.slow
def test_a_wheel_installed_elsewhere_trains_sweeps_and_plays(tmp_path):
    # build from a copy of what the wheel is made of: setuptools' build folder inside a
    # checkout keeps files of earlier builds (modules since removed) and packs them too
    source = tmp_path / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, source / name)
    for folder in ("crs_mujoco", "models", "train", "foxglove", "analysis"):
        shutil.copytree(
            ROOT / folder, source / folder, ignore=shutil.ignore_patterns("__pycache__")
        )
    dist = tmp_path / "dist"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--quiet",
            "-w",
            str(dist),
            str(source),
        ],
        check=True,
        cwd=tmp_path,
    )
    (wheel,) = dist.glob("crs_mujoco-*.whl")
    with zipfile.ZipFile(wheel) as whl:
        names = whl.namelist()
    assert (
        "crs_mujoco/analysis/aggregate.py" in names
        and "crs_mujoco/presets/walled_paper.toml" in names
    )
    assert not [n for n in names if n.startswith("crs_mujoco/analysis/results")]
    venv = tmp_path / "venv"
    subprocess.run([sys._base_executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    # the test environment's dependencies, but not its (editable) crs_mujoco: a plain path
    # line does not run the .pth files of that folder, so its editable finder stays out
    (Path(site) / "_test_environment.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [str(python), "-m", "pip", "install", "--quiet", "--no-deps", str(wheel)], check=True
    )
    # every dependency the wheel declares (no extras) is there, at a version it accepts
    check = subprocess.run([str(python), "-c", DEPENDENCY_CHECK], capture_output=True, text=True)
    assert check.returncode == 0, check.stdout + check.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["MUJOCO_GL"] = env.get("MUJOCO_GL", "egl")

    def run(*args: str) -> str:
        proc = subprocess.run(
            [str(venv / "bin" / "crs-mujoco"), *args],
            cwd=work,
            env=env,
            capture_output=True,
            text=True,
        )
        assert proc.returncode == 0, f"crs-mujoco {' '.join(args)}:\n{proc.stdout}\n{proc.stderr}"
        return proc.stdout

    where = subprocess.run(
        [str(python), "-c", "import crs_mujoco; print(crs_mujoco.__file__)"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert Path(where).is_relative_to(venv), where
    assert run("--version").strip() == f"crs-mujoco {crs_mujoco.__version__}"
    run("rollout", "--episodes", "4", "--num-envs", "2", "--quiet", "--out", "rollout")
    assert (work / "rollout" / "summary.json").is_file()
    run(
        "train", "--preset", "smoke", "--episodes", "2", "--test-episodes", "2",
        "--set", "dqn.learning_starts=10", "--set", "env.max_steps=30", "--quiet", "--out", "run",
    )  # fmt: skip
    assert (work / "run" / "policy.pt").is_file()
    run("sweep", "r0", "--quick", "--setting", "walled", "--quiet", "--out", "sweep")
    assert len(list((work / "sweep" / "rows").glob("*.json"))) == 4
    # the analysis ships with the package: the sweep's rows, analysed from the wheel
    out = run("analyze", "sweep", "--out", "analysis", "--bootstrap", "100")
    assert "4 rows" in out
    verdicts = (work / "analysis" / "verdicts.md").read_text()
    assert "No verdict: no claim has a panel in these rows: r0: training curves of 4" in verdicts
    assert (work / "analysis" / "figures" / "fig05_r0_walled-halfplane.png").is_file()
    play = (
        "import crs_mujoco; env = crs_mujoco.parallel_env(boundary='wall'); "
        "obs, info = env.reset(seed=0); "
        "obs, *_ = env.step({a: 8 for a in env.agents}); print(sorted(obs))"
    )
    out = subprocess.run(
        [str(python), "-c", play], cwd=work, env=env, capture_output=True, text=True, check=True
    )
    assert "pursuer_0" in out.stdout
    module = subprocess.run(
        [str(python), "-m", "crs_mujoco", "--version"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
    )
    assert module.returncode == 0 and crs_mujoco.__version__ in module.stdout
