"""`python -m vs6577_eval.cli`: the `vs6577` command."""

import sys

from . import main

sys.exit(main())
