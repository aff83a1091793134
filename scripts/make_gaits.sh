#!/bin/sh
# Regenerate the optimal gaits, gaits/<mechanism>.json: each line is the command that wrote the
# committed file or one of its seeds (options are also recorded in each file, "options").
# Interrupted runs resume from .checkpoints/. Run from the repository root: sh scripts/make_gaits.sh
# (biped optimize writes runs/<mechanism>_gait.json unless given --out, and an existing file only
# with --force: each line names the committed file it rewrites)
set -e
biped optimize --mechanism kneed --clearance 0 --impulse-floor 1e-4 --out gaits/kneed.json --force
# the robust kneed variant: forces and touch-down impulse inside 0.8 mu, 0.01 N s on the old toe
# (README, "Tracking controller": it walks 10 % mass error and 1 N s pushes; COT 0.1467)
biped optimize --mechanism kneed --clearance 0 --impulse-floor 0.01 --friction-margin 0.2 --out gaits/robust/kneed.json --force
# the step-robust kneed variant, from the robust one: the swing toe touches down moving down at
# least as fast as forward, so on a raised ground its early touch-down stays in the cone (README,
# "Tracking controller"; COT 0.2846)
biped optimize --mechanism kneed --impulse-floor 0.01 --friction-margin 0.2 --touchdown-steepness 1 \
    --gait gaits/robust/kneed.json --stages min_cot,refine --stage-substeps refine=16 --tracking-gain phase_variable=time \
    --out gaits/robust/kneed_steep.json --force
# the push-ready kneed variant: at every single-support node a horizontal hip impulse of either
# sign is admissible (a forward one holds the stance toe inside 0.95 mu, a backward one lifts it),
# from the robust one (COT 0.1455) ...
biped optimize --mechanism kneed --clearance 0 --impulse-floor 0.01 --friction-margin 0.2 --push-ready 0.05 \
    --gait gaits/robust/kneed.json --out gaits/seeds/kneed_push_ready.json --force
# ... then touching down with -v_z >= 0.5 |v_x| (README, "Tracking controller": the whole bar; COT 0.2001)
biped optimize --mechanism kneed --clearance 0 --impulse-floor 0.01 --friction-margin 0.2 --push-ready 0.05 \
    --touchdown-steepness 0.5 --gait gaits/seeds/kneed_push_ready.json --stages min_cot,refine \
    --stage-substeps refine=16 --out gaits/robust/kneed_push_ready.json --force
biped optimize --mechanism semi_compass --out gaits/semi_compass.json --force
# the step-ready semi_compass variant, from it: the swing toe stays >= 1 cm up from the middle of
# the kneed swing into the straight swing (no dip at the knee lock) and touches down steeply
# (README, "Tracking controller": it walks a 1 cm step up and down; COT 0.0577)
biped optimize --mechanism semi_compass --touchdown-steepness 1 --straight-clearance 0.01 \
    --gait gaits/semi_compass.json --tracking-gain friction_margin=0.25 --out gaits/robust/semi_compass_step.json --force
# semi_telescopic: the cold start (COT 0.27) ...
biped optimize --mechanism semi_telescopic --out gaits/seeds/semi_telescopic_cold.json --force
# ... its spring stiffness co-optimized (k 2870 N/m, COT 0.0401), which leaves the cold start's basin ...
biped optimize --mechanism semi_telescopic --gait gaits/seeds/semi_telescopic_cold.json \
    --substeps 8 --stages min_cot --optimize-stiffness 500:8000 --error-tol 1e-9 --out gaits/seeds/semi_telescopic_stiffness.json --force
# ... and optimized on the 2000 N/m robot from there (COT 0.0456); together under 2 minutes
biped optimize --mechanism semi_telescopic --gait gaits/seeds/semi_telescopic_stiffness.json --substeps 8 --stages min_cot --out gaits/semi_telescopic.json --force
# the mass-robust semi_telescopic variant, from it: one gait for the x0.9, x1 and x1.1 plants
# (shared phase times and actuated joints in single support, every plant's own springs and
# constraints), forces inside 0.8 mu, a steep touch-down (README, "Tracking controller"; COT 0.476)
biped optimize --mechanism semi_telescopic --gait gaits/semi_telescopic.json --substeps 8 --stages feasible,min_cot \
    --mass-scales 0.9,1.1 --friction-margin 0.2 --touchdown-steepness 1 --out gaits/robust/semi_telescopic_mass.json --force
# ... and its x0.9 and x1.1 members written into it, solved with its x1 gait held (the line above
# predates the members), tracked with the mass estimate, which follows the member of the mass it
# estimates (README, "Tracking controller"; 339 s). In session 15's venv the line above no longer
# reproduced the file (COT 0.615 after 711 min_cot iterations, stopped): this one starts from the file
biped optimize --mechanism semi_telescopic --gait gaits/robust/semi_telescopic_mass.json --substeps 8 \
    --stages feasible --accept feasible=1e-7:1e-5 --mass-scales 0.9,1.1 --hold-nominal --friction-margin 0.2 \
    --touchdown-steepness 1 --tracking-gain mass_rate=2 --out gaits/robust/semi_telescopic_mass.json --force
# the step-ready semi_telescopic variant, from it (the same three masses): the swing toe stays
# >= 1 cm up from mid-swing to the knee lock (--straight-clearance), and at every node of the
# straight swing an early touch-down's impulse would be inside the cone (--touchdown-approach 0.9
# --approach-impulse), tracked with the touch-down impulse rows (README, "Tracking controller":
# the bar but for the impulses; COT 0.823; 368 s)
biped optimize --mechanism semi_telescopic --gait gaits/robust/semi_telescopic_mass.json --substeps 8 \
    --stages feasible --accept feasible=1e-7:1e-5 --mass-scales 0.9,1.1 --friction-margin 0.2 \
    --straight-clearance 0.01 --touchdown-steepness 0.5 --touchdown-approach 0.9 --approach-impulse \
    --tracking-gain mass_rate=2 --tracking-gain impulse_horizon=0.02 --out gaits/robust/semi_telescopic_step.json --force
# the springy shins' bouncing stance needs the finer integrator in min_cot already: from a
# 3-substep min_cot the refine's projection lands on another gait (README); the feasible stage
# stops once it is feasible (--accept) instead of polishing its torque regularization (40 s)
biped optimize --mechanism springy_shin --substeps 6 --stages feasible,min_cot --accept feasible=1e-8:1e-5 --error-tol 1e-9 --out gaits/springy_shin.json --force
# the robust springy_shin variant: a grounded spring stays 1 cm from its stop (README, "Tracking
# controller": it walks 10 % mass error and 0.5 N s pushes over 50 ms; COT 0.0144)
biped optimize --mechanism springy_shin --substeps 6 --stages feasible,min_cot --accept feasible=1e-8:1e-5 \
    --error-tol 1e-9 --spring-margin 0.01 --out gaits/robust/springy_shin.json --force
# the step-ready springy_shin variant, from it: a 3 cm swing bump, a steep approach over the last
# fifth of the swing (its early toe lands inside the cone), forces inside 0.8 mu, and tracked with
# the time as phase variable and the online mass estimate (README, "Tracking controller": the bar but
# for the impulses behind its springs; COT 0.0343)
biped optimize --mechanism springy_shin --substeps 6 --stages min_cot --error-tol 1e-9 --spring-margin 0.01 \
    --clearance 0.03 --touchdown-steepness 1.6 --touchdown-approach 0.2 --friction-margin 0.2 --knee-margin 0.02 \
    --gait gaits/robust/springy_shin.json --tracking-gain phase_variable=time --tracking-gain mass_rate=2 \
    --out gaits/robust/springy_shin_step.json --force
# the springy_shin stiffness optimum (README, "Design studies"; not a committed gait)
biped optimize --mechanism springy_shin --gait gaits/springy_shin.json --substeps 6 --stages min_cot \
    --optimize-stiffness 500:8000 --error-tol 1e-9 --out gaits/seeds/springy_shin_stiffness.json --force
