"""`python -m fcsim ...`: the same as the `fcsim` command."""

from fcsim.cli import console_main

console_main()
