"""``python -m ilfas_cosim`` = ``ilfas-cosim`` (how ``run`` starts its node processes)."""

import sys

from .cli import main

sys.exit(main())
