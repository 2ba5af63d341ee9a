"""``python -m dobdrive.scenarios.cli``: the ``dobdrive`` command."""

import sys

from dobdrive.scenarios.cli import main

sys.exit(main())
