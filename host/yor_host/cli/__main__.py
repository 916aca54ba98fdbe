"""``python -m yor_host.cli``: the same as the ``yor`` command."""

import sys

from yor_host.cli import main

sys.exit(main())
