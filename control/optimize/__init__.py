"""Gait optimization: the multiple-shooting NLP (nlp.py), its IPOPT driver with stages and
checkpoints (solve.py), initial guesses, export to a gait file, one gait for several plants
(multi_plant.py) and the paper's own single-shooting method (baseline.py)."""
