"""experiments/push_admissibility.py (bench/push_admissibility.py's scan): the sliding push it estimates a
Coulomb toe's slide from, by its invariants."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from biped.control.formats.gait import read_gait
from biped.dynamics.impact import impact_map, push_response
from biped.dynamics.model import load_model
from biped.experiments import push_admissibility

GAITS = Path(__file__).resolve().parents[1] / "gaits"
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _samples(name: str, every: int):
    g = read_gait(GAITS / name)
    bm = load_model(g.mechanism)
    data = bm.create_data()
    cset = bm.mechanism.phases[0].constraints
    ph = g.phases[0]
    for i in range(0, len(ph.q), every):
        q = ph.q[i]
        yield bm, data, cset, q, impact_map(bm, data, q, ph.v[i], cset).v_plus, ph.tau[i]


@pytest.mark.parametrize("name", ["robust/springy_shin_step.json", "robust/semi_telescopic_step.json"])
def test_the_sliding_push_slides_on_the_cone_edge_holds_the_rest_and_creates_no_energy(name):
    """Behind a free spring the push that presses the toe slides it (the held impulse is outside the
    cone): the sliding impact leaves the toe at zero vertical velocity and sliding, with the
    locked joints still; the momentum change is the push plus the toe's impulse L_z (-s mu, 1) and
    the locks' impulses (nothing on the other joints); the impact takes energy out of the pushed
    motion (v- + M^-1 P e_x) rather than putting some in; and the slide it starts decelerates and
    stops, within a millimetre."""
    seen = 0
    for bm, data, cset, q, v, tau in _samples(name, 25):
        P = 0.5 if push_response(bm, data, q, cset, "toe_left").held[1] > 0 else -0.5
        hit = push_admissibility.sliding_push(bm, data, q, v, cset, "toe_left", P)
        assert hit is not None
        v_plus, lz, s, _ = hit
        pin.computeJointJacobians(bm.model, data, q)
        pin.updateFramePlacements(bm.model, data)
        J = pin.getFrameJacobian(bm.model, data, bm.toe_frame["toe_left"], LWA)
        assert abs(J[2] @ v_plus) < 1e-12 and s * (J[0] @ v_plus) > 0 and lz >= 0
        locked = [bm.idx(j) for j in cset.locked]
        assert np.max(np.abs(v_plus[locked])) < 1e-12
        M = pin.crba(bm.model, data, q)
        e = np.zeros(bm.nv)
        e[bm.idx("base_x")] = P
        residual = M @ (v_plus - v) - e - (J[2] - s * bm.friction * J[0]) * lz
        free = [i for i in range(bm.nv) if i not in locked]
        assert np.max(np.abs(residual[free])) < 1e-12
        v_pushed = v + np.linalg.solve(M, e)
        assert v_plus @ M @ v_plus <= v_pushed @ M @ v_pushed
        dist, t = push_admissibility.coulomb_slide(bm, data, q, v, tau, cset, "toe_left", P)
        assert 0 < dist < 1e-3 and 0 < t < 0.01
        seen += 1
    assert seen >= 10


def test_a_toe_whose_held_push_impulse_is_inside_the_cone_does_not_slide():
    """The push-ready kneed gait holds either push inside the cone at every sample: the sliding
    impact then has no consistent solution (the sticking and sliding contact modes exclude each
    other for one toe), so no slide is estimated."""
    seen = 0
    for bm, data, cset, q, v, tau in _samples("robust/kneed_push_ready.json", 20):
        r = push_response(bm, data, q, cset, "toe_left")
        assert r.held[1] > 0 and r.friction_ratio() < bm.friction
        assert push_admissibility.sliding_push(bm, data, q, v, cset, "toe_left", 0.5) is None
        assert push_admissibility.coulomb_slide(bm, data, q, v, tau, cset, "toe_left", 0.5) is None
        seen += 1
    assert seen >= 10
