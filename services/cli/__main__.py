"""`python -m services.cli`: the `railsweep` command."""

import sys

from services.cli.launch import main

sys.exit(main())
