"""Analysis of sweep results: aggregation over seeds, the paper's figures, verdicts.

`python -m analysis SOURCE... --out DIR` (see `analysis/aggregate.py`). The modules:

- `rows`: result rows read, checked and consolidated; `aggregate`: the points, their
  bootstrap, the results table and the whole analysis;
- `stats`: the statistics and words of the verdicts; `panels`: points grouped by panel;
- the rules, one module per family of claims: `verdicts` (the paper's section 5 on the
  test results, with the baselines and cross-play comparisons), `reward_curves` (its
  training curves), `channel` (its future work: the channel, mixed teams);
- what is written: `verdicts_md` (verdicts.md), `blocks` (training.md), `figures`;
- commands over the analysis: `rebuild`, `compare`, `blind_start`.
"""
