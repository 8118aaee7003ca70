"""``python -m gqjax.cli``: the same as the ``gqjax`` script."""

import sys

from gqjax.cli.app import main

sys.exit(main())
