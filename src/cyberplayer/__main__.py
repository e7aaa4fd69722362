"""``python -m cyberplayer`` is the ``cyberplayer`` command."""

import sys

from .cli import main

sys.exit(main())
