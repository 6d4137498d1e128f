"""``python -m graspbench.cli``."""

import sys

from graspbench.cli import main

sys.exit(main())
