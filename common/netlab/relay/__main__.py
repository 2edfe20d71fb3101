"""``python -m common.netlab.relay``: see :mod:`common.netlab.relay.cli`."""

import sys

from common.netlab.relay.cli import main

sys.exit(main())
