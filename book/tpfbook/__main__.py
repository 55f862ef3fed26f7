"""``python -m tpfbook COMMAND``: the book's studies (see :mod:`tpfbook.cli`)."""

import sys

from .cli import main

sys.exit(main())
