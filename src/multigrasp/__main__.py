"""``python -m multigrasp`` = the ``multigrasp`` command."""

import sys

from multigrasp.cli import main

sys.exit(main())
