"""`python -m morphdistill` is the `morphdistill` command."""

import sys

from morphdistill.cli import main

sys.exit(main())
