"""Optimization (``optimize/``) and tracking control (``track/``) over the dynamics, and the file
formats they read and write (``formats/``)."""
