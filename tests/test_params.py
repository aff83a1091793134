"""Parameter files: the reference values, the springy-shin split, and every kind of malformed file."""

from __future__ import annotations

import copy
import math
import re
import tomllib
from pathlib import Path

import pytest

from biped.robots.params import DEFAULT_PARAMS, ParamsError, RobotParams, load_params, params_from_dict

TOTAL_MASS = 4.076  # kg, the reference robot


# ---- helpers: edit the reference file as text, section-aware ---------------------------------
def _reference_text() -> str:
    return DEFAULT_PARAMS.read_text()


def edit_toml(text: str, section: str, key: str, value: str | None) -> str:
    """Replace ``key = ...`` inside ``[section]`` by ``key = value`` (``None`` deletes the line).

    Adds the key at the end of the section if it is not there. Raises if the section is absent,
    so a typo in a test cannot silently produce an unmodified file.
    """
    out: list[str] = []
    current = None
    found_section = done = False
    key_re = re.compile(rf"^\s*{re.escape(key)}\s*=")
    lines = text.splitlines()
    for line in lines:
        header = re.match(r"^\s*\[([A-Za-z_]+)\]", line)
        if header:
            if current == section and not done and value is not None:
                out.append(f"{key} = {value}")
                done = True
            current = header.group(1)
            found_section |= current == section
        elif current == section and key_re.match(line):
            done = True
            if value is not None:
                out.append(f"{key} = {value}")
            continue
        out.append(line)
    if current == section and not done and value is not None:
        out.append(f"{key} = {value}")
        done = True
    if not found_section:
        raise AssertionError(f"test helper: no section [{section}] in the reference file")
    if not done:
        raise AssertionError(f"test helper: no key {section}.{key} to delete")
    return "\n".join(out) + "\n"


def drop_section(text: str, section: str) -> str:
    out, current, found = [], None, False
    for line in text.splitlines():
        header = re.match(r"^\s*\[([A-Za-z_]+)\]", line)
        if header:
            current = header.group(1)
            found |= current == section
        if current != section:
            out.append(line)
    assert found, f"test helper: no section [{section}]"
    return "\n".join(out) + "\n"


def write(tmp_path: Path, text: str, name: str = "robot.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def raw_reference() -> dict:
    return tomllib.loads(_reference_text())


# ---- the reference file ------------------------------------------------------------------------
def test_default_file_loads():
    p = load_params()
    assert isinstance(p, RobotParams)
    assert p.name == "tarmer"
    assert Path(p.source).name == "tarmer.toml"
    assert p.environment.gravity == 9.81
    assert p.thigh.length == 0.22 and p.shin.length == 0.22
    assert p.springy_shin.stiffness == 2000.0
    # an explicit path gives the same values
    assert load_params(DEFAULT_PARAMS).as_dict() == p.as_dict()


def test_total_mass_rigid_and_springy():
    p = load_params()
    assert abs(p.total_mass - TOTAL_MASS) < 1e-12
    assert abs(p.springy_total_mass - TOTAL_MASS) < 1e-12
    # recomputed from the raw numbers, not through the properties
    d = p.as_dict()
    rigid = d["torso"]["mass"] + 2 * (d["thigh"]["mass"] + d["shin"]["mass"])
    s = d["springy_shin"]
    springy = d["torso"]["mass"] + 2 * (d["thigh"]["mass"] + s["upper_mass"] + s["lower_mass"])
    assert abs(rigid - TOTAL_MASS) < 1e-12
    assert abs(springy - TOTAL_MASS) < 1e-12


def test_springy_split_equals_rigid_shin():
    """Upper + lower part at full length: same mass, CoM and pitch inertia as the rigid shin."""
    p = load_params()
    sh, sp = p.shin, p.springy_shin
    m1, c1, i1 = sp.upper_mass, sp.upper_com, sp.upper_inertia  # CoM below the knee
    m2, c2, i2 = sp.lower_mass, sh.length - sp.lower_com, sp.lower_inertia  # full length: s = 0
    m = m1 + m2
    com = (m1 * c1 + m2 * c2) / m
    inertia = i1 + m1 * (c1 - com) ** 2 + i2 + m2 * (c2 - com) ** 2  # parallel-axis theorem
    assert abs(m - sh.mass) < 1e-12
    assert abs(com - sh.com) < 1e-12
    assert abs(com - 0.08) < 1e-12
    assert abs(inertia - sh.inertia) < 1e-12
    assert abs(inertia - 1.5e-3) < 1e-12


# ---- malformed files: the message names the field ---------------------------------------------
@pytest.mark.parametrize(
    "section, key, value, fragments",
    [
        ("thigh", "mass", None, ["thigh.mass", "missing"]),
        ("springy_shin", "stroke", None, ["springy_shin.stroke", "missing"]),
        ("shin", "length", '"0.22"', ["shin.length", "expected a number"]),
        ("motors", "torque_limit", "true", ["motors.torque_limit", "expected a number"]),
        ("torso", "mass", "-2.076", ["torso.mass", "> 0"]),
        ("thigh", "mass", "0.0", ["thigh.mass", "> 0"]),
        ("springy_shin", "damping", "-1.0", ["springy_shin.damping", ">= 0"]),
        ("springy_shin", "stiffness", "nan", ["springy_shin.stiffness", "finite"]),
        ("environment", "gravity", "inf", ["environment.gravity", "finite"]),
        ("thigh", "colour", "1.0", ["thigh.colour", "unknown field"]),
        ("thigh", "com", "0.30", ["thigh.com"]),  # beyond the thigh length
        ("limits", "knee_min", "-0.1", ["limits.knee_min"]),  # hyperextension
        ("limits", "hip_min", "2.0", ["limits.hip_min"]),  # above hip_max
    ],
)
def test_malformed_field_is_named(tmp_path, section, key, value, fragments):
    path = write(tmp_path, edit_toml(_reference_text(), section, key, value))
    with pytest.raises(ParamsError) as exc:
        load_params(path)
    msg = str(exc.value)
    for frag in fragments:
        assert frag in msg, f"{frag!r} not in {msg!r}"
    assert str(path) in msg  # and it says which file


def test_zero_damping_is_accepted(tmp_path):
    """Fields that may be zero are not rejected (the reference damping is 0 already; set it explicitly)."""
    p = load_params(write(tmp_path, edit_toml(_reference_text(), "springy_shin", "damping", "0")))
    assert p.springy_shin.damping == 0.0


def test_unknown_top_level_field(tmp_path):
    path = write(tmp_path, _reference_text() + "\n[wheels]\ncount = 3\n")
    with pytest.raises(ParamsError, match="wheels"):
        load_params(path)


@pytest.mark.parametrize("section", ["motors", "visual", "springy_shin"])
def test_missing_section(tmp_path, section):
    path = write(tmp_path, drop_section(_reference_text(), section))
    with pytest.raises(ParamsError) as exc:
        load_params(path)
    assert f"[{section}]" in str(exc.value) and "missing" in str(exc.value)


def test_missing_name(tmp_path):
    text = "\n".join(l for l in _reference_text().splitlines() if not l.startswith("name ="))
    with pytest.raises(ParamsError, match="name"):
        load_params(write(tmp_path, text))


def test_invalid_toml_syntax(tmp_path):
    path = write(tmp_path, _reference_text().replace("mass = 0.55", "mass = = 0.55", 1))
    with pytest.raises(ParamsError, match="not valid TOML") as exc:
        load_params(path)
    assert str(path) in str(exc.value)


def test_nonexistent_path(tmp_path):
    path = tmp_path / "no_such_robot.toml"
    with pytest.raises(ParamsError, match="no such parameter file") as exc:
        load_params(path)
    assert "no_such_robot.toml" in str(exc.value)


def test_params_error_is_a_value_error():
    assert issubclass(ParamsError, ValueError)


# ---- params_from_dict -----------------------------------------------------------------------
def test_params_from_dict_round_trip():
    p = load_params()
    q = params_from_dict(p.as_dict())
    assert q.source == "<dict>"
    assert q.as_dict() == p.as_dict()
    assert params_from_dict(raw_reference()).as_dict() == p.as_dict()


@pytest.mark.parametrize(
    "mutate, fragment",
    [
        (lambda d: d["thigh"].pop("mass"), "thigh.mass"),
        (lambda d: d["shin"].__setitem__("inertia", "1.5e-3"), "shin.inertia"),
        (lambda d: d["torso"].__setitem__("mass", -1.0), "torso.mass"),
        (lambda d: d["springy_shin"].__setitem__("lower_mass", math.nan), "springy_shin.lower_mass"),
        (lambda d: d["visual"].__setitem__("size", 1.0), "visual.size"),
        (lambda d: d.pop("limits"), "[limits]"),
        (lambda d: d.__setitem__("extra", {}), "extra"),
        (lambda d: d.__setitem__("name", ""), "name"),
        (lambda d: d.__setitem__("thigh", 3.0), "[thigh]"),
    ],
)
def test_params_from_dict_errors(mutate, fragment):
    raw = copy.deepcopy(raw_reference())
    params_from_dict(copy.deepcopy(raw))  # unmodified: fine
    mutate(raw)
    with pytest.raises(ParamsError) as exc:
        params_from_dict(raw, source="mine")
    assert fragment in str(exc.value)
    assert "mine" in str(exc.value)


def test_params_from_dict_rejects_non_mapping():
    with pytest.raises(ParamsError):
        params_from_dict([1, 2, 3])  # type: ignore[arg-type]
