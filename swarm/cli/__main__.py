"""``python -m swarm.cli``: the ``swarm-search`` dispatcher (:func:`swarm.cli.dispatch.main`)."""

import sys

from swarm.cli.dispatch import main

sys.exit(main())
