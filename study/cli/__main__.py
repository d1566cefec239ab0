"""``python -m study.cli``: the ``trackcoach`` command line."""

import sys

from study.cli import main

sys.exit(main())
