"""``python -m offboard.cli``: the ``offboard`` command."""

import sys

from offboard.cli.main import main

sys.exit(main())
