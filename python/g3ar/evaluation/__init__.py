"""The evaluation harness: the paper's comparisons and ablations, measured the same way.

``python -m g3ar.evaluation`` (or ``scripts/evaluate.sh``) runs three suites and writes markdown
tables, plots and the raw rows to ``docs/results/``:

- ``synthetic``: G3AR against the VGGT-Long- and MERG3R-style baselines on the same backbone and
  chunk budget (95 images, 35 overlap), plus the paper's ablations (alignment topology, candidate
  edges, temporal-order removal, global Sim(3) pose-graph refinement), on synthetic surveys with
  the simulated and the classical backbone.
- ``scaling``: the pipeline on nested subsets of the ``large`` survey (500 to 5,000 images): time
  per stage, pairs verified, peak memory, and the fitted growth exponent of total time.
- ``real``: g3ar (classical backbone) against COLMAP through pycolmap on a real aerial set, its
  incremental and global mappers with spatial (GPS) or sequential matching, in the same run.

``--quick`` runs the smallest cases (CI). Each run happens in its own process (its peak memory is
its own) and in its own workspace under ``--work``; variants that share stages with another
(same chunks, say) start from hard links of that workspace's stages, so a stage is computed once
and its recorded time counts for every variant that uses it.
"""
from .runner import G3arRun, run_g3ar  # noqa: F401
from .variants import VARIANTS, Variant  # noqa: F401
