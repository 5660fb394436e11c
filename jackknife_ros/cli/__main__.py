"""``python -m jackknife_ros.cli`` is the ``jackknife`` command."""
import sys

from jackknife_ros.cli import main

if __name__ == '__main__':  # a worker process's start-up may import this module; it must not run the CLI
    sys.exit(main())
