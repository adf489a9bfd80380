"""`python -m services.cli`: the `railsweep` command."""

import sys

from services.cli.main import main

sys.exit(main())
