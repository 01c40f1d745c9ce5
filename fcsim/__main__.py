"""`python -m fcsim ...`: the same as the `fcsim` command."""

import sys

from fcsim.cli import main

sys.exit(main())
