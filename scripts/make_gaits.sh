#!/bin/sh
# Regenerate the committed optimal gaits, gaits/<mechanism>.json, from cold starts (or, for the
# springy mechanisms, from their rigid-shin relative's committed gait). Each line is the exact
# command that wrote the committed file; its options are also recorded in the file ("options").
# Interrupted runs resume from .checkpoints/. Run from the repository root: sh scripts/make_gaits.sh
set -e
biped optimize --mechanism kneed --clearance 0 --impulse-margin 1e-4
biped optimize --mechanism semi_compass
biped optimize --mechanism springy_shin --warm-start gaits/kneed.json
