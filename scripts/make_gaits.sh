#!/bin/sh
# Regenerate the optimal gaits, gaits/<mechanism>.json: kneed, semi_compass and springy_shin from
# cold starts, semi_telescopic from a seed in gaits/seeds/. Each line is the command that wrote the
# committed file; its options are also recorded in the file ("options"). The kneed and
# semi_compass files were written by their lines at commit e0d5b2d; the NLP has since gained
# interior rate rows and lift-off toe rows, and the same lines now give kneed COT 0.0823 (the
# seed below) and semi_compass COT 0.0523 (README, "Gait optimization").
# Interrupted runs resume from .checkpoints/. Run from the repository root: sh scripts/make_gaits.sh
set -e
biped optimize --mechanism kneed --clearance 0 --impulse-margin 1e-4
biped optimize --mechanism semi_compass
# seed: a semi_telescopic optimum of an earlier NLP version (README, "Gait optimization"); the
# committed file (this line, before the held-toe row at stop strikes) fails that check
biped optimize --mechanism semi_telescopic --warm-start gaits/seeds/semi_telescopic.json
# the current NLP's kneed optimum (see README: gaits/kneed.json was written by the line above at
# an earlier version of the NLP)
biped optimize --mechanism kneed --clearance 0 --impulse-margin 1e-4 --out gaits/seeds/kneed.json
# cold start; --error-tol 1e-10 doubles the refine's RK4 substeps to 16 (error 3.8e-10 at 8,
# 2.5e-11 at 16). The committed file was written by this line at commit 9ed2ac5, before the NLP's
# held-toe row at stop strikes; it fails that check, and the line no longer converges (README)
biped optimize --mechanism springy_shin --error-tol 1e-10
