"""From the checkout's root, the package resolves to the checkout's folders: the README runs."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _run_from_root(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-"],
        input=code,
        cwd=ROOT,  # the source folder hri_games/ comes first on sys.path
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README, flags=re.DOTALL)


def test_subpackages_resolve_to_the_checkout_folders():
    result = _run_from_root(
        "import hri_games.envs, hri_games.agents, hri_games.benchmarks as b\n"
        "print(hri_games.envs.__file__); print(hri_games.agents.__file__); print(b.__file__)\n"
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == [
        str(ROOT / folder / "__init__.py") for folder in ("envs", "agents", "benchmarks")
    ]


def test_readme_quick_start_prints_what_the_readme_says():
    quick_start = _python_blocks()[0]
    (claimed,) = re.findall(r"It prints `([^`]*)`", README)
    result = _run_from_root(quick_start)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == claimed


def test_readme_gymnasium_ids_make_from_the_root():
    views = next(block for block in _python_blocks() if "gym.make(" in block)
    result = _run_from_root(views + "print(env.observation_space.shape, vec.num_envs)\n")
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[-1] == "1024"
