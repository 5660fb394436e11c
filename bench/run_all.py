"""Run every benchmark script of bench/ in turn (``make bench``). Numbers are printed, never judged."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: Arguments for a `make bench` pass (the latency benchmark's own default is the issue's 10 minutes).
ARGS = {'bench_observer_latency.py': ['--duration', '60'], 'bench_graph.py': ['--hog', '--executors']}


def main() -> int:
    failed = []
    for script in sorted(HERE.glob('bench_*.py')):
        print(f'\n=== {script.name} ===', flush=True)
        if subprocess.run([sys.executable, str(script), *ARGS.get(script.name, [])], cwd=HERE.parent).returncode != 0:
            failed.append(script.name)
    if failed:
        print(f'\nfailed: {", ".join(failed)}', file=sys.stderr)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
