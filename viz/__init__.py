"""Meshcat views, offline HTML/PNG snapshots and the paper's figures (matplotlib).

Modules: ``trajectory`` (load, validate and resample a run record or gait file),
``meshcat_view`` (the meshcat scene, live playback, self-contained HTML export), ``snapshot``
(PNG of one instant through headless Chromium), ``figures`` (stick diagram, torques, phase
portrait, ground forces) and ``cli`` (the ``biped show`` and ``biped figures`` subcommands).
"""
