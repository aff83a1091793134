"""The committed gait files (package data): ``<mechanism>.json`` (each mechanism's optimum for the
default robot), ``robust/*.json`` and ``seeds/*.json``. Find them through :mod:`biped.robots.paths`."""
