"""Analysis of sweep results: aggregation over seeds, the paper's figures, verdicts.

`python -m analysis SOURCE... --out DIR` (see `analysis/aggregate.py`).
"""
