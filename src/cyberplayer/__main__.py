"""``python -m cyberplayer`` is the ``cyberplayer`` command."""

import sys

from cyberplayer.app.main import main

sys.exit(main())
