"""``python -m vsadyn.bench``: the simulator's speed benchmark (`vsadyn.sim.bench`)."""

import sys

from vsadyn.sim.bench import main

if __name__ == "__main__":
    sys.exit(main())
