import sys

from common.netlab.relay.engine import main

sys.exit(main())
