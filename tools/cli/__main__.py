"""`python -m fallin.tools.cli ...`: the `fallin` command, for the child processes of a run (and a checkout without
it)."""

import sys

from fallin.tools.cli.main import main

sys.exit(main())
