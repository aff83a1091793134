"""Periodicity error of one step: relabelled end-of-step state against the start state.

The end state is taken after the step's closing event map (an impact where the schedule ends
with one, e.g. semi_compass's touch-down), the legs are swapped by name and base_x is shifted
back by the stride; the error is the 2-norm of the difference of the stacked (q, v) vectors
(units mixed as the state is: m, rad, m/s, rad/s), as issue and paper define it.

The closing map is the plain plastic impact onto the schedule's impact set, the one the gait NLP
uses: the error is a distance, not a verdict on the impact (whether its impulses are admissible,
a released toe lifts, ... is the gait check's and the simulator's job).
"""

from __future__ import annotations

import numpy as np

from biped.dynamics.impact import impact_map
from biped.dynamics.model import BipedModel


def relabelled_end_state(bm: BipedModel, q_end: np.ndarray, v_end: np.ndarray, stride: float):
    """(q, v) after the closing event map, legs swapped, base_x shifted back by ``stride`` (m)."""
    data = bm.create_data()
    k = len(bm.mechanism.phases) - 1
    q_end, v_end = np.asarray(q_end, float), np.asarray(v_end, float)
    if bm.mechanism.phases[k].end.kind == "take_off":
        v_plus = v_end
    else:
        v_plus = impact_map(bm, data, q_end, v_end, bm.mechanism.impact_constraints(k)).v_plus
    return bm.swap_state(q_end, v_plus, shift_x=stride)


def periodic_error(bm: BipedModel, q0, v0, q_end, v_end, stride: float) -> float:
    """2-norm of (relabelled end state - start state)."""
    q1, v1 = relabelled_end_state(bm, q_end, v_end, stride)
    return float(np.linalg.norm(np.concatenate([q1 - np.asarray(q0, float), v1 - np.asarray(v0, float)])))
