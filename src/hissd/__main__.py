"""``python -m hissd``: the command line (what the sweep runs in each process)."""

import sys

from hissd.cli import main

sys.exit(main())
