"""biped: planar biped robots with different leg mechanisms, on Pinocchio and ProxQP.

The code lives in three sub-packages that map to the repository's top-level folders:
``biped.robots`` (robots/), ``biped.dynamics`` (dynamics/) and ``biped.control`` (control/).
"""

__version__ = "0.1.0"
