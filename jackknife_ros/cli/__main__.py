"""``python -m jackknife_ros.cli`` is the ``jackknife`` command."""
import sys

from jackknife_ros.cli import main

sys.exit(main())
