"""`python -m fallin.tools.cli ...`: the `fallin` command for a run's child processes, which need no script on PATH."""

import sys

from fallin.tools.cli.main import main

sys.exit(main())
