#!/bin/sh
# Regenerate the optimal gaits, gaits/<mechanism>.json, each line the command that wrote the
# committed file (its options are also recorded in the file, "options"); all from cold starts.
# The kneed and semi_compass files were written by their lines at commit e0d5b2d; the NLP has
# since changed (interior rate rows, lift-off toe rows, the scaled min_cot objective) and the same
# lines now give kneed COT 0.0807 and semi_compass COT 0.0503 (README, "Gait optimization").
# Interrupted runs resume from .checkpoints/. Run from the repository root: sh scripts/make_gaits.sh
set -e
biped optimize --mechanism kneed --clearance 0 --impulse-margin 1e-4
biped optimize --mechanism semi_compass
biped optimize --mechanism semi_telescopic
# the springy shins' bouncing stance needs the finer integrator in min_cot already: from a
# 3-substep min_cot the refine's projection lands on another gait (README)
biped optimize --mechanism springy_shin --substeps 6 --stages feasible,min_cot --error-tol 1e-9
