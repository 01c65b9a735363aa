"""``python -m edgedrive.cli``: the same as the ``edgedrive`` command."""

import sys

from edgedrive.cli import main

sys.exit(main())
