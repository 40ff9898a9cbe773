"""`python -m maglev_bringup.cli ...`: the `maglev` command."""
import sys

from . import main

sys.exit(main())
