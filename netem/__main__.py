"""`python -m netem` is the `netem` command."""

import sys

from netem.cli import main

sys.exit(main())
