"""Gait files, optimization, whole-body control and the `biped` command."""
