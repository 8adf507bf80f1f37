"""studies: one causal evaluation of every detector, its tables and figures, and the study scripts.

- `studies.metrics`: events, the continuous filter (causal and the paper's acausal mode), DFn, DD,
  FPn, FP per hour, the oracle, operating points.
- `studies.report`: the evaluation grid of a detector, ``results.json`` (schema 1) and ``results.md``.
- `studies.figures`: the PNG figures (filter sweep, per-level bars, DD distributions, example traces).

Importing the package loads neither matplotlib nor a detector; import the modules you need.
"""
