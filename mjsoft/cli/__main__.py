import sys

from mjsoft.cli.main import main

sys.exit(main())
