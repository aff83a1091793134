"""biped: planar biped robots with different leg mechanisms, on Pinocchio and ProxQP.

The code lives in four sub-packages that map to the repository's top-level folders:
``biped.robots`` (robots/), ``biped.dynamics`` (dynamics/), ``biped.control`` (control/) and
``biped.viz`` (viz/).
"""

__version__ = "0.1.0"
