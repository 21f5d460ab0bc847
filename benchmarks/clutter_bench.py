"""The VGN/GIGA clutter-removal benchmark on the MuJoCo mock (issue 17): ``clutter-bench`` as a script.

    python benchmarks/clutter_bench.py [--rounds 5] [--seeds 0-2] [--checkpoint C.pt] [--quick] [--full]

The code is ``robot_app/clutter_bench.py`` (installed, so the ``clutter-bench`` console script and
``make bench-clutter`` run it from anywhere); its docstring describes the protocol and outputs.
"""

from __future__ import annotations

import sys
from pathlib import Path

# Run as a script: the repository root gives the packages.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from robot_app.clutter_bench import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main())
