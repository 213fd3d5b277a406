"""``python -m m2oe.cli``: the ``m2oe`` command (``torchrun … -m m2oe.cli train`` uses this)."""

import sys

from m2oe.cli import main

sys.exit(main())
