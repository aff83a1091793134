"""What a raised ground does to a gait's touch-down: the impulse if the landing toe met the ground early.

On a ground that rises by H beyond the step, the swing toe lands when it is H above the flat
ground, earlier than planned. For each gait file this takes the last sample of the touch-down
phase at which the landing toe is at least H above z = 0 (H = 0, 2.5, 5, 10 mm), and applies the
touch-down's plastic impact map there (`dynamics/impact.py:impact_map`, the same constraint set as
the planned touch-down): the new toe's |L_x| / L_z (the friction cone needs it below mu = 0.8),
the old toe's normal impulse L_z (N s, it must stay >= 0) and the toe's velocity (m/s) before it.
A toe that stays below H through the phase meets the step's edge instead (a stub).

Run:  python bench/early_touchdown.py [GAIT ...]   (default: the committed gaits and their variants)
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin

from biped.robots.paths import committed_gaits

HEIGHTS = (0.0, 0.0025, 0.005, 0.01)  # m


def early_touchdowns(path: str, heights=HEIGHTS) -> list[dict]:
    """One row per height H (m): the impact at the last sample whose landing toe is >= H up."""
    from biped.control.formats.gait import model_for_gait, read_gait
    from biped.dynamics.impact import impact_map
    from biped.dynamics.model import load_model

    gait = read_gait(path)
    bm = model_for_gait(load_model(gait.mechanism), gait)
    data = bm.model.createData()
    mech = bm.mechanism
    k = next(i for i, ph in enumerate(mech.phases) if ph.end.kind == "touch_down")
    toe = mech.phases[k].end.target
    fid = bm.toe_frame[toe]
    cset = mech.impact_constraints(k)
    new = cset.contacts.index(toe)
    ph = gait.phases[k]
    z = []
    for q in ph.q:
        pin.framesForwardKinematics(bm.model, data, q)
        z.append(float(data.oMf[fid].translation[2]))
    z = np.array(z)
    rows = []
    for h in heights:
        above = np.flatnonzero(z >= h - 1e-9)
        if h > 0 and not len(above):  # the toe stays below H through the phase: a raised ground stubs it
            rows.append({"height": h, "t_before": None})
            continue
        i = int(above[-1]) if h > 0 else len(z) - 1
        q, v = ph.q[i], ph.v[i]
        pin.forwardKinematics(bm.model, data, q, v)
        pin.updateFramePlacements(bm.model, data)
        vel = pin.getFrameVelocity(bm.model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear
        res = impact_map(bm, data, q, v, cset)
        lx, lz = res.impulse[2 * new], res.impulse[2 * new + 1]
        old = [float(res.impulse[2 * c + 1]) for c in range(len(cset.contacts)) if c != new]
        rows.append({"height": h, "t_before": float(ph.t[-1] - ph.t[i]), "toe_vx": float(vel[0]), "toe_vz": float(vel[2]),
                     "ratio": abs(lx) / lz if lz > 0 else float("inf"), "new_lz": float(lz),
                     "old_lz": min(old) if old else None})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("gaits", nargs="*", help="gait files (default gaits/*.json and gaits/robust/*.json)")
    args = ap.parse_args()
    paths = args.gaits or [str(p) for p in committed_gaits()]
    print("| gait | H mm | ms before | toe v (m/s) | new toe abs(Lx)/Lz | new toe Lz N s | old toe Lz N s |")
    print("|---|---|---|---|---|---|---|")
    for path in paths:
        for r in early_touchdowns(path):
            if r["t_before"] is None:
                print(f"| {path} | {r['height'] * 1e3:.1f} | the toe stays lower through the phase: it meets the step's edge | | | | |")
                continue
            old = "" if r["old_lz"] is None else f"{r['old_lz']:.4f}"
            print(f"| {path} | {r['height'] * 1e3:.1f} | {r['t_before'] * 1e3:.0f} | ({r['toe_vx']:+.2f}, {r['toe_vz']:+.2f}) "
                  f"| {r['ratio']:.3f} | {r['new_lz']:.4f} | {old} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
