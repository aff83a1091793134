"""Experiments over the library: design studies on Dask (study.py), the paper's Table 1 (table1.py) and the
robustness benches' walks and tables (robustness.py, largest_survived.py, push_admissibility.py; bench_runs.py)."""
