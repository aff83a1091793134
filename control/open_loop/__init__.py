"""Open-loop controllers of the replay simulator: a gait file's torques replayed on the file's clock
(gait.py, :class:`GaitReplay`) and the keyframe PD demonstration step (keyframe_pd.py)."""
