"""studies: the study scripts of the comparison, their registry of methods, their Markdown and figures.

- `studies.methods`: the registry of methods (name -> family, factory, training data) every study reads,
  and the one identification of a study's arm.
- `studies.compare` (the main comparison), `studies.real` (a real 6-DoF arm), `studies.madcnn_data` (the
  MAD-CNN authors' recordings), `studies.robustness`, `studies.safety`, `studies.learning`,
  `studies.evaluate`, `studies.excitation`: the studies, each a command (``python -m studies.<name>``).
- `studies.report`: ``results.md`` (the verdict first); `studies.markdown`: its numbers and tables;
  `studies.figures`: the PNG figures; `studies.cells`: where a study's cells run (here, local processes, Ray).

The evaluation every study uses is the library's public `vsadyn.metrics`; `studies.metrics`,
`studies.stats` and `studies.tradeoff` forward to it for one release. Importing the package loads neither
matplotlib nor a detector; import the modules you need.
"""
