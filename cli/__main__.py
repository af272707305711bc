"""``python -m handloop.cli``: the same as the ``handloop`` command."""

import sys

from handloop.cli import main

sys.exit(main())
