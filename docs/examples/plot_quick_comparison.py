"""
A quick comparison
==================

``python -m studies.compare`` fits every detector on the paper's protocol and scores it with one evaluation
(`vsadyn.metrics`). Here it runs at a very small scale (``--quick --scale 0.02``: the test data at 2 % of the
protocol's durations, about ten collisions per level) on three detectors; its numbers say little, but the
outputs are those of the full study: ``results.md``, ``results.json`` and the figures. ``make compare`` runs it
at paper scale.
"""

import contextlib
import io
import json
import shutil
import tempfile
from pathlib import Path

import matplotlib.image as mpimg
import matplotlib.pyplot as plt

from studies import compare

out = Path(tempfile.mkdtemp(prefix="vsa-compare-"))
world = out / "one_process.json"  # a scenario file: the simulator integrates in this process (no workers)
world.write_text(json.dumps({"sim": {"n_workers": 1}}))
with contextlib.redirect_stdout(io.StringIO()):  # the command prints its whole report
    compare.run(["--quick", "--scale", "0.02", "--methods", "MOB-dyn", "Adaptive", "Oracle",
                 "--scenario", str(world), "--out", str(out), "--no-progress"])
report = (out / "results.md").read_text()
section = report.split("\n## Operating points")[1].split("\n## ")[0]
print("\n".join(section.strip().splitlines()[1:]).strip())  # the operating points' table
tradeoff, sweep = (mpimg.imread(out / "figures" / name) for name in ("tradeoff.png", "filter_sweep.png"))
shutil.rmtree(out)

# %%
# The trade-off figure: each detector's detected share against its false alarms per hour as its threshold is
# scaled 0.5-3x at its operating filter.
fig, ax = plt.subplots(figsize=(8, 5))
ax.imshow(tradeoff)
ax.set_axis_off()
fig.tight_layout()

# %%
# The detection delay and failures against the causal filter's length, the sweep the operating point is
# chosen from.
fig, ax = plt.subplots(figsize=(8, 5))
ax.imshow(sweep)
ax.set_axis_off()
fig.tight_layout()
