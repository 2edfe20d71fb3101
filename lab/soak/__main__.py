"""``python -m lab.soak``: see :mod:`lab.soak.run`."""

import sys

from lab.soak.run import main

sys.exit(main())
