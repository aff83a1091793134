"""The software versions a gait file records (control/provenance.py)."""

import platform

import numpy as np
import pinocchio as pin
import scipy

from biped.control.formats.provenance import SOLVER_STACK, software_versions


def test_the_versions_are_the_installed_packages():
    v = software_versions()
    assert set(v) == set(SOLVER_STACK) | {"python"}
    assert v["numpy"] == np.__version__ and v["scipy"] == scipy.__version__
    assert v["pin"] == pin.__version__  # the registry's pin is the pinocchio it imports
    assert v["python"] == platform.python_version()


def test_a_missing_package_is_named_not_installed():
    assert software_versions(("no-such-distribution-xyz",))["no-such-distribution-xyz"] == "not installed"
