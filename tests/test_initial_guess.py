"""First guesses of the gait NLP from a gait file: the springy mechanisms from their rigid relatives."""

import numpy as np
import pytest

from biped.control.formats.gait import read_gait
from biped.control.optimize.initial_guess import related_gait
from biped.control.optimize.nlp import GaitNLP, TranscriptionOptions
from biped.dynamics.model import load_model
from biped.dynamics.phase import forward_dynamics

PAIRS = [("springy_shin", "gaits/kneed.json"), ("semi_telescopic", "gaits/semi_compass.json")]


@pytest.mark.parametrize("mechanism,path", PAIRS)
def test_related_gait_springs_carry_the_rigid_gaits_axial_ground_force(mechanism, path):
    """Quasi-static deflection: k c = the rigid gait's ground force along the shin, for every
    toe on the ground; free shins at their stop; the first stance toe where it was, on the ground."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    rigid_gait = read_gait(root / path)
    bm = load_model(mechanism)
    rigid = load_model(rigid_gait.mechanism)
    nlp = GaitNLP(bm, TranscriptionOptions(segments=2, substeps=1, cot_weight=0.0))
    g = related_gait(nlp, rigid_gait)
    assert [p.name for p in g.phases] == [p.name for p in nlp.phases]
    k = {s.joint: s.stiffness for s in bm.springs}
    d, rd = bm.create_data(), rigid.create_data()
    src = {p.name: p for p in rigid_gait.phases}
    checked = 0
    for ph, sched in zip(g.phases, nlp.phases):
        if ph.name not in src:
            continue
        sp = src[ph.name]
        cset = rigid.mechanism.phases[[p.name for p in rigid.mechanism.phases].index(ph.name)].constraints
        for r in range(0, len(ph.t), 37):
            q = ph.q[r]
            for shin in ("shin_left", "shin_right"):
                toe = "toe_" + shin.split("_")[1]
                c = q[bm.idx(shin)]
                if toe not in sched.contacts or shin in sched.locked:
                    assert c == 0.0
                    continue
                # the independent axial force: the ground force on the toe dotted with the unit
                # vector from the toe to the knee, from the shin's absolute angle hip - knee
                f = forward_dynamics(rigid, rd, sp.q[r], sp.v[r], sp.tau[r], cset).forces
                i = cset.contacts.index(toe)
                side = shin.split("_")[1]
                phi = sp.q[r, rigid.idx(f"hip_{side}")] - sp.q[r, rigid.idx(f"knee_{side}")]
                axis = np.array([-np.sin(phi), np.cos(phi)])
                expect = np.clip(f[2 * i: 2 * i + 2] @ axis / k[shin], 0.0, bm.upper_limit[bm.idx(shin)])
                assert c == pytest.approx(expect, abs=1e-9)
                checked += 1
            toe0 = sched.contacts[0]
            assert bm.toe_position(d, q, toe0) == pytest.approx(rigid.toe_position(rd, sp.q[r], toe0), abs=1e-9)
    assert checked >= 10
    if "double_support" in src:
        # the rigid rear leg unloads to its take-off, so the rear spring extends to its stop over
        # the double support, where the springy schedule's joint_stop ends it
        ds = g.phases[-1]
        assert ds.name == "double_support" and nlp.phases[-1].end.kind == "joint_stop"
        c = ds.q[:, bm.idx("shin_left")]
        assert c[0] > 1e-3 and c[-1] < 0.05 * c[0]
