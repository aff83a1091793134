"""``biped info --mechanism NAME``: the model (joints, masses) and its phase schedule with the
degrees of freedom each phase leaves."""

from __future__ import annotations

from biped.cli._common import add_common


def register(subparsers) -> None:
    p = subparsers.add_parser("info", help="show a mechanism's model and phase schedule")
    add_common(p)
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from biped.api import load_robot
    from biped.dynamics.constraints import dof

    bm = load_robot(args.mechanism, args.params)
    data = bm.create_data()
    q = np.zeros(bm.nv)
    q[bm.idx("base_z")] = 0.4
    for j in bm.joint_names:
        if j.startswith(("hip_", "knee_")):
            q[bm.idx(j)] = 0.2
    print(f"mechanism {bm.name}: {bm.mechanism.description}")
    print(f"  urdf      {bm.mechanism.urdf}")
    print(f"  joints    {', '.join(bm.joint_names)}  (nq = nv = {bm.nv})")
    print(f"  motors    {', '.join(bm.motors)}  |tau| <= {bm.torque_limit} N m, |rate| <= {bm.velocity_limit} rad/s")
    print(f"  mass      {bm.total_mass:.6f} kg, g = {bm.gravity} m/s^2, friction {bm.friction}")
    for s in bm.springs:
        print(f"  spring    {s.joint}: k = {s.stiffness} N/m, rest {s.rest} m, damping {s.damping} N s/m")
    print("  phases (one step, left leg in stance):")
    for ph in bm.mechanism.phases:
        n = dof(bm, data, q, ph.constraints)
        print(
            f"    {ph.name:<24} n = {n}, m = {len(ph.motors)}  contacts [{', '.join(ph.contacts)}]"
            f"  locked [{', '.join(ph.locked)}]  ends at {ph.end.kind}({ph.end.target})"
        )
    return 0
