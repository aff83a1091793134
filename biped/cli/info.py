"""``biped info --mechanism NAME``: the model (joints, masses) and its phase schedule with the
degrees of freedom each phase leaves."""

from __future__ import annotations

from biped.cli._common import add_common, add_json, emit


def register(subparsers) -> None:
    p = subparsers.add_parser("info", help="show a mechanism's model and phase schedule")
    add_common(p)
    add_json(p)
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
    phases = []
    for ph in bm.mechanism.phases:
        n = dof(bm, data, q, ph.constraints)
        print(
            f"    {ph.name:<24} n = {n}, m = {len(ph.motors)}  contacts [{', '.join(ph.contacts)}]"
            f"  locked [{', '.join(ph.locked)}]  ends at {ph.end.kind}({ph.end.target})"
        )
        phases.append({"name": ph.name, "dof": n, "motors": list(ph.motors), "contacts": list(ph.contacts),
                       "locked": list(ph.locked), "end": f"{ph.end.kind}({ph.end.target})"})
    emit(args, {"mechanism": bm.name, "description": bm.mechanism.description, "urdf": str(bm.mechanism.urdf),
                "joints": list(bm.joint_names), "motors": list(bm.motors), "torque_limit": bm.torque_limit,
                "velocity_limit": bm.velocity_limit, "mass": bm.total_mass, "gravity": bm.gravity,
                "friction": bm.friction, "springs": [{"joint": s.joint, "stiffness": s.stiffness, "rest": s.rest,
                                                      "damping": s.damping} for s in bm.springs],
                "phases": phases})
    return 0
