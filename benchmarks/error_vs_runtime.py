"""The error-against-run-time report (same as `planetsim report`):

python benchmarks/error_vs_runtime.py [--quick] [--out report]
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim.report import main  # noqa: E402

sys.exit(main())
