"""`python -m hrljax.bench`; see `hrljax.bench.cli`."""

import sys

from hrljax.bench.cli import main

sys.exit(main())
