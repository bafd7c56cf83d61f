"""A new user's first minutes, measured: install into a fresh venv, then the main job; and the package
installed as a wheel (not editable), run from another folder.

    python benchmarks/fresh_install.py [--skip-wheel] [--keep DIR]

1. editable: a new venv, `pip install -e <checkout>` (every dependency; pip's cache and the index
   as this machine has them), then the README's main job (`mtsafe-bench run --agent bc-safe
   --protocol standard --preset quick`) with an empty data folder and numba cache. Install and run
   are timed separately, as the README states them.
2. wheel: another venv, `pip install <checkout>` (a built wheel: nothing read from the checkout
   afterwards), then `mtsafe-bench run --agent bc-safe --preset tiny --tasks EasySparse` from an
   empty folder outside the checkout: the text encoder, task metadata and agents must all come
   from site-packages.
Exit status 0 only if every command succeeded.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import venv
from pathlib import Path

CHECKOUT = Path(__file__).resolve().parent.parent


def timed(command: list[str], cwd: Path, env: dict[str, str], label: str) -> float:
    start = time.perf_counter()
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        print(done.stdout[-3000:], done.stderr[-3000:], sep="\n")
        raise SystemExit(f"{label}: exit {done.returncode}")
    print(f"{label}: {seconds / 60:.0f} min {seconds % 60:.0f} s")
    return seconds


def fresh(root: Path, name: str) -> tuple[Path, dict[str, str]]:
    """A new venv and an environment with empty data and numba caches."""
    home = root / name
    venv.create(home / "venv", with_pip=True)
    env = {**os.environ, "MTSAFE_DATA_DIR": str(home / "data"), "NUMBA_CACHE_DIR": str(home / "numba"),
           "PATH": f"{home / 'venv' / 'bin'}{os.pathsep}{os.environ['PATH']}"}
    env.pop("PYTHONPATH", None)
    (home / "work").mkdir()
    return home, env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--skip-wheel", action="store_true")
    parser.add_argument("--keep", type=Path, help="build the venvs here and keep them (default: a temporary folder)")
    args = parser.parse_args()
    root = args.keep or Path(tempfile.mkdtemp(prefix="mtsafe-fresh-"))
    try:
        home, env = fresh(root, "editable")
        pip = [str(home / "venv" / "bin" / "python"), "-m", "pip", "install", "--quiet"]
        timed([*pip, "-e", str(CHECKOUT)], home / "work", env, "editable install, every dependency")
        timed(["mtsafe-bench", "run", "--agent", "bc-safe", "--protocol", "standard", "--preset", "quick",
               "--out", str(home / "work" / "runs")], CHECKOUT, env, "main job (quick), empty data and numba cache")
        if not args.skip_wheel:
            home, env = fresh(root, "wheel")
            pip = [str(home / "venv" / "bin" / "python"), "-m", "pip", "install", "--quiet"]
            timed([*pip, str(CHECKOUT)], home / "work", env, "wheel install (pip install <checkout>)")
            timed(["mtsafe-bench", "run", "--agent", "bc-safe", "--preset", "tiny", "--tasks", "EasySparse"],
                  home / "work", env, "tiny run from a folder outside the checkout")
            found = subprocess.run([str(home / "venv" / "bin" / "python"), "-c",
                                    "import mtsafe_bench, mtsafe_agents; print(mtsafe_bench.__file__)"],
                                   cwd=home / "work", env=env, capture_output=True, text=True, check=True).stdout
            assert "site-packages" in found, f"mtsafe_bench imported from {found}"
            print(f"the wheel's package: {found.strip()}")
    finally:
        if args.keep is None:
            shutil.rmtree(root, ignore_errors=True)
    print("all commands succeeded")


if __name__ == "__main__":
    sys.exit(main())
