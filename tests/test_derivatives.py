"""Analytic phase-dynamics derivatives against central differences of the forward dynamics."""

import numpy as np
import pytest
from states import all_phases, generic_torque, phase_id, phase_state

from biped.dynamics.derivatives import forward_dynamics_derivatives
from biped.dynamics.phase import forward_dynamics

PHASES = all_phases()


@pytest.mark.parametrize("item", PHASES, ids=phase_id)
def test_derivatives_match_central_differences(item):
    m, k = item
    bm, cset, q, v = phase_state(m, k)
    tau = generic_torque(bm, bm.mechanism.phases[k])
    data = bm.create_data()
    d = forward_dynamics_derivatives(bm, data, q, v, tau, cset)
    acc = forward_dynamics(bm, data, q, v, tau, cset)
    np.testing.assert_allclose(d.qdd, acc.qdd, rtol=0, atol=1e-10 * (1 + np.abs(acc.qdd).max()))
    np.testing.assert_allclose(d.forces, acc.forces, rtol=0, atol=1e-9 * (1 + np.abs(acc.forces).max(initial=0)))

    def fd(which):
        out_a, out_f = [], []
        for i in range(bm.nv):
            e = 1e-6
            args_p = [q.copy(), v.copy(), tau.copy()]
            args_m = [q.copy(), v.copy(), tau.copy()]
            args_p[which][i] += e
            args_m[which][i] -= e
            ap = forward_dynamics(bm, data, *args_p, cset)
            am = forward_dynamics(bm, data, *args_m, cset)
            out_a.append((ap.qdd - am.qdd) / (2 * e))
            out_f.append((ap.forces - am.forces) / (2 * e))
        return np.array(out_a).T, np.array(out_f).T

    for which, (da, df) in enumerate([(d.dqdd_dq, d.dforces_dq), (d.dqdd_dv, d.dforces_dv),
                                      (d.dqdd_dtau, d.dforces_dtau)]):
        fa, ff = fd(which)
        scale_a = 1.0 + np.abs(fa).max()
        assert np.abs(da - fa).max() < 1e-5 * scale_a, ("qdd", which, np.abs(da - fa).max())
        if ff.size:
            scale_f = 1.0 + np.abs(ff).max()
            assert np.abs(df - ff).max() < 1e-5 * scale_f, ("forces", which, np.abs(df - ff).max())
