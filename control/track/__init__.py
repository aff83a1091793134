"""Tracking control: the 1 kHz whole-body QP (wbc.py; its gains in gains.py, each mode's QP and its
row blocks in mode_qp.py) on a gait reference (reference.py), the online mass estimate and schedule,
the closed loop on a plant (loop.py) and the controller in its own process."""
