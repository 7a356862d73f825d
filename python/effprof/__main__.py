"""python -m effprof: the effprof command line."""

import sys

from effprof.cli import main

sys.exit(main())
