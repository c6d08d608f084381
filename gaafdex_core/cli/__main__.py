"""``python -m gaafdex_core.cli``: the ``gaafdex`` command."""

import sys

from gaafdex_core.cli import main

sys.exit(main())
