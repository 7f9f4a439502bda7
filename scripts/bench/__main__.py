"""``python -m shieldgame.scripts.bench``: the same as ``shieldgame bench``."""

import sys

from shieldgame.scripts.bench import main

sys.exit(main())
