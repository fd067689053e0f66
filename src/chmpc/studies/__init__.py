"""Studies: the paper's Section V reproduced, and the same cases over grids of starts.

- :mod:`~chmpc.studies.reproduce`: the six cases (three scenarios x level-1 / level-2 humans);
- :mod:`~chmpc.studies.robustness`: the cases over each scenario's grid of starts;
- :mod:`~chmpc.studies.crossing`: the crossing with several human cars in closed loop, per
  mix of the humans' levels.

They return results; pictures are drawn by :mod:`chmpc.viz` at the CLI's request.
Imports: core, engine and scenarios; never eval, viz, gym or the CLI.
"""
