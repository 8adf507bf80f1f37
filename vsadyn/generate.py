"""``python -m vsadyn.generate``: the simulator's dataset command (`vsadyn.sim.generate`)."""

import sys

from vsadyn.sim.generate import main

if __name__ == "__main__":
    sys.exit(main())
