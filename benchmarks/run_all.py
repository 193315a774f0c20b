"""Run every benchmark script in this folder and keep their reports.

    python benchmarks/run_all.py                 # all bench_*.py
    python benchmarks/run_all.py shapes engine   # only bench_shapes.py and bench_engine.py

Each script prints a markdown report; it is also written to benchmarks/out/<name>.md together
with the machine and the date, ready to be copied into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import datetime
import platform
import subprocess
import sys
from pathlib import Path

from _machine import machine

HERE = Path(__file__).resolve().parent


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("names", nargs="*", help="benchmark names (bench_<name>.py); default all")
    args = parser.parse_args(argv)
    scripts = sorted(HERE.glob("bench_*.py"))
    if args.names:
        wanted = {f"bench_{n}.py" for n in args.names}
        unknown = wanted - {s.name for s in scripts}
        if unknown:
            parser.error(f"no such benchmark: {', '.join(sorted(unknown))}")
        scripts = [s for s in scripts if s.name in wanted]
    out_dir = HERE / "out"
    out_dir.mkdir(exist_ok=True)
    header = f"Machine: {machine()}, Python {platform.python_version()}; date: {datetime.date.today().isoformat()}\n\n"
    failed = []
    for script in scripts:
        print(f"== {script.name}", flush=True)
        run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True)
        print(run.stdout, end="")
        if run.returncode != 0:
            failed.append(script.name)
            print(run.stderr, file=sys.stderr)
        (out_dir / f"{script.stem}.md").write_text(header + run.stdout)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
