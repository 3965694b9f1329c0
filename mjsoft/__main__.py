"""``python -m mjsoft``: the ``mjsoft`` command line."""

import sys

from mjsoft.cli.main import main

sys.exit(main())
