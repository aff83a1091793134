#!/bin/sh
# Regenerate the gait library over speed, gaits/library/<mechanism>/<mechanism>_<speed>.json: for each
# mechanism, the periodic minimum-COT gait at 0.4, 0.5, 0.7 and 0.8 m/s (0.6 m/s is the committed
# gaits/<mechanism>.json), each warm-started from its neighbour towards 0.6 m/s (the clock rescaled to
# the new speed). From a converged neighbour the feasible stage is skipped (its torque
# regularization leaves the basin): min_cot then refine (3 RK4 substeps, then 8), but springy_shin
# as its committed line, min_cot at 6 substeps (from a 3-substep min_cot its refine lands on another
# gait; scripts/make_gaits.sh). kneed keeps its committed line's --clearance 0 --impulse-floor 1e-4.
# `biped track --speed` walks them (docs/guide/track.md, "Speed on command"). Run from the repository root:
#   sh scripts/make_library.sh        (each line ~1-7 min on a loaded 2-core machine; every line rewrites its --out)
set -e
L=gaits/library
mkdir -p $L/kneed $L/springy_shin $L/semi_telescopic $L/semi_compass
biped optimize -m semi_compass --stages min_cot,refine --speed 0.7 --warm-start gaits/semi_compass.json --out $L/semi_compass/semi_compass_0.70.json --force
biped optimize -m semi_compass --stages min_cot,refine --speed 0.8 --warm-start $L/semi_compass/semi_compass_0.70.json --out $L/semi_compass/semi_compass_0.80.json --force
biped optimize -m semi_compass --stages min_cot,refine --speed 0.5 --warm-start gaits/semi_compass.json --out $L/semi_compass/semi_compass_0.50.json --force
biped optimize -m semi_compass --stages min_cot,refine --speed 0.4 --warm-start $L/semi_compass/semi_compass_0.50.json --out $L/semi_compass/semi_compass_0.40.json --force
biped optimize -m springy_shin --substeps 6 --stages min_cot --error-tol 1e-9 --speed 0.7 --warm-start gaits/springy_shin.json --out $L/springy_shin/springy_shin_0.70.json --force
biped optimize -m springy_shin --substeps 6 --stages min_cot --error-tol 1e-9 --speed 0.8 --warm-start $L/springy_shin/springy_shin_0.70.json --out $L/springy_shin/springy_shin_0.80.json --force
biped optimize -m springy_shin --substeps 6 --stages min_cot --error-tol 1e-9 --speed 0.5 --warm-start gaits/springy_shin.json --out $L/springy_shin/springy_shin_0.50.json --force
biped optimize -m springy_shin --substeps 6 --stages min_cot --error-tol 1e-9 --speed 0.4 --warm-start $L/springy_shin/springy_shin_0.50.json --out $L/springy_shin/springy_shin_0.40.json --force
biped optimize -m kneed --clearance 0 --impulse-floor 1e-4 --stages min_cot,refine --speed 0.7 --warm-start gaits/kneed.json --out $L/kneed/kneed_0.70.json --force
biped optimize -m kneed --clearance 0 --impulse-floor 1e-4 --stages min_cot,refine --speed 0.8 --warm-start $L/kneed/kneed_0.70.json --out $L/kneed/kneed_0.80.json --force
biped optimize -m kneed --clearance 0 --impulse-floor 1e-4 --stages min_cot,refine --speed 0.5 --warm-start gaits/kneed.json --out $L/kneed/kneed_0.50.json --force
biped optimize -m kneed --clearance 0 --impulse-floor 1e-4 --stages min_cot,refine --speed 0.4 --warm-start $L/kneed/kneed_0.50.json --out $L/kneed/kneed_0.40.json --force
biped optimize -m semi_telescopic --stages min_cot,refine --speed 0.7 --warm-start gaits/semi_telescopic.json --out $L/semi_telescopic/semi_telescopic_0.70.json --force
biped optimize -m semi_telescopic --stages min_cot,refine --speed 0.8 --warm-start $L/semi_telescopic/semi_telescopic_0.70.json --out $L/semi_telescopic/semi_telescopic_0.80.json --force
biped optimize -m semi_telescopic --stages min_cot,refine --speed 0.5 --warm-start gaits/semi_telescopic.json --out $L/semi_telescopic/semi_telescopic_0.50.json --force
biped optimize -m semi_telescopic --stages min_cot,refine --speed 0.4 --warm-start $L/semi_telescopic/semi_telescopic_0.50.json --out $L/semi_telescopic/semi_telescopic_0.40.json --force
