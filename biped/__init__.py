"""biped: planar biped robots with different leg mechanisms, on Pinocchio and ProxQP.

The code lives in sub-packages that map to the repository's top-level folders:
``biped.robots`` (robots/), ``biped.dynamics`` (dynamics/), ``biped.control`` (control/),
``biped.experiments`` (experiments/), ``biped.viz`` (viz/) and the committed gait files
``biped.gaits`` (gaits/, found through :mod:`biped.robots.paths`). The main entry points are here,
imported when first used (``import biped`` stays cheap; see :mod:`biped.api`):

    biped.load_robot(mechanism, params=None)    # the Pinocchio model
    biped.read_gait(path_or_mechanism)          # a gait file, or a mechanism's committed gait
    biped.simulate(gait, steps=1)               # open-loop replay: .cot .stride .speed .steps .fell .to_json()
    biped.track(gait, steps=20, **disturbances) # closed loop (ProxQP whole-body controller)
    biped.optimize(mechanism, **options)        # the staged gait NLP (IPOPT) -> a Gait
"""

__version__ = "0.1.0"

__all__ = ["load_robot", "read_gait", "simulate", "track", "optimize", "__version__"]

_API = frozenset({"load_robot", "read_gait", "simulate", "track", "optimize", "Simulation", "TrackedWalk"})


def __getattr__(name: str):
    if name in _API:
        from biped import api

        return getattr(api, name)
    raise AttributeError(f"module 'biped' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _API)
