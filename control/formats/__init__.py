"""File formats: ``biped-gait/1`` (gait.py), ``biped-sim/1`` (sim_record.py) and ``biped-track/1``
(track_record.py), each with its writer, reader and validator; the checks a reader runs on a gait
file against its robot (gait_check.py) and the software provenance written into optimized files."""
