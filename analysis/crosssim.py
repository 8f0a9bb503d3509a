"""``python -m analysis.crosssim RUN_DIR [RUN_DIR ...] --out REPORT_DIR``: the
cross-simulator report (the paper's tables, the transfer matrix, figures, report.md).

The logic lives in ``sumo_grid.report.crosssim`` so that an installed package runs the
same as the ``sumo-grid-crosssim`` command.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sumo_grid.report.crosssim import main

if __name__ == "__main__":
    sys.exit(main())
