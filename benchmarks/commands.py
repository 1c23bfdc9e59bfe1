"""Wall time of the README's commands, run as a user runs them.

Each round runs every command once, one after another, in a fresh process
through the installed ``rcam-bench`` entry point, with its output in a
temporary folder; the rounds interleave the commands so that a machine
that slows down for a minute slows each of them alike. Prints every run,
then each command's median over the rounds, with the machine's speed
beside (:mod:`host`). Caches are warm: a first round that is not counted
fills them (the compiled kernels, the trims, the open-loop analysis) if a
fresh installation has not.

Issue 14's figures: the main job at most 30 s, the nominal scenario
without its report 3 s, ``rcam-bench --help`` 0.5 s.

Run: python benchmarks/commands.py [--rounds 5] [--only nominal help]
"""

from __future__ import annotations

import argparse
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from host import Stolen, machine_text  # noqa: E402

COMMANDS = {
    "main": ("the main job: rcam-bench evaluate controllers/classical.py", 30.0,
             ["evaluate", "controllers/classical.py"]),
    "nominal": ("rcam-bench evaluate controllers/classical.py --scenario nominal --no-report", 3.0,
                ["evaluate", "controllers/classical.py", "--scenario", "nominal", "--no-report"]),
    "help": ("rcam-bench --help", 0.5, ["--help"]),
}
"""name: (what the README calls it, issue 14's target [s], arguments of rcam-bench)."""


def entry_point() -> str:
    """The ``rcam-bench`` beside this interpreter (the virtual environment's), else the one on PATH."""
    here = Path(sys.executable).with_name("rcam-bench")
    found = str(here) if here.is_file() else shutil.which("rcam-bench")
    if found is None:
        sys.exit("rcam-bench is not installed: pip install -e . first")
    return found


def run(exe: str, args: list[str], out: Path) -> tuple[float, int]:
    """(wall seconds, exit code) of one command, its output folder ``out``."""
    extra = ["--out", str(out)] if args[0] == "evaluate" else []
    t0 = time.perf_counter()
    done = subprocess.run([exe, *args, *extra], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True)
    wall = time.perf_counter() - t0
    if done.returncode not in (0, 1):  # 1 is a FAILED verdict, still a whole run
        sys.exit(f"{' '.join(args)} exited {done.returncode}:\n{done.stderr[-2000:]}")
    return wall, done.returncode


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--only", nargs="+", choices=sorted(COMMANDS), default=list(COMMANDS))
    parser.add_argument("--no-warm-up", action="store_true", help="count the first round too")
    args = parser.parse_args(argv)
    exe = entry_point()
    names = [n for n in COMMANDS if n in args.only]
    print(f"python {platform.python_version()}, {platform.machine()}; {exe}", flush=True)
    walls: dict[str, list[float]] = {n: [] for n in names}
    with tempfile.TemporaryDirectory(prefix="rcam-bench-commands-") as tmp, Stolen() as everything:
        if not args.no_warm_up:
            for n in names:
                run(exe, COMMANDS[n][2], Path(tmp) / f"warm-{n}")
        for k in range(args.rounds):
            for n in names:
                with Stolen() as stolen:
                    wall, code = run(exe, COMMANDS[n][2], Path(tmp) / f"{n}-{k}")
                walls[n].append(wall)
                print(f"round {k + 1} {n:<8} {wall:7.2f} s  exit {code}  [{machine_text(stolen)}]", flush=True)
    print(f"\nmedians over {args.rounds} interleaved rounds [{machine_text(everything)} over all of them]")
    for n in names:
        text, target, _ = COMMANDS[n]
        w = walls[n]
        print(f"{statistics.median(w):7.2f} s  (min {min(w):.2f}, max {max(w):.2f}; target {target:g} s)  {text}")


if __name__ == "__main__":
    main()
