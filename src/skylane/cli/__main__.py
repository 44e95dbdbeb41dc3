"""``python -m skylane.cli``: the ``skylane`` command."""

import sys

from skylane.cli import main

sys.exit(main())
