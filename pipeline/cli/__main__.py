"""``python -m pipeline.cli ...``: the same as the ``cascade`` console script (the batch script
of ``cascade sbatch`` and the benchmarks run it so)."""

from __future__ import annotations

import sys

from pipeline.cli.entry import main

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
