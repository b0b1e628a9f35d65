"""``python -m pamarm``: the ``pamarm`` command line."""

import sys

from pamarm.cli import main

sys.exit(main())
