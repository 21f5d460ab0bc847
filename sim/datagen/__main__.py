"""``python -m sim.datagen``: the same as ``grasp-datagen``."""

from sim.datagen.cli import main

raise SystemExit(main())
