"""``python -m edgs_jax``: the ``edgs`` command line (see ``edgs_jax.cli``)."""

import sys

from edgs_jax.cli import main

sys.exit(main())
