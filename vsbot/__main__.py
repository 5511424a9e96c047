"""``python -m vsbot``: the same as the ``vsbot`` command."""

import sys

from vsbot.cli import main

sys.exit(main())
