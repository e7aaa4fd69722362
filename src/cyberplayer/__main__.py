"""``python -m cyberplayer`` is the ``cyberplayer`` command."""

import sys

from cyberplayer.app.cli import main

sys.exit(main())
