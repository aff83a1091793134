"""Experiments over the library: design studies on Dask (study.py) and the paper's Table 1 (table1.py)."""
