"""``python -m streamer`` is the ``omnistream`` command."""

import sys

from .cli import main

sys.exit(main())
