"""URDF generation: committed files up to date, loadable, valid for independent consumers."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from lagrangian import SPRINGY, joint_names

from biped.dynamics.model import load_model
from biped.robots.generate import MECHANISMS, urdf_path, urdf_string, write_all
from biped.robots.params import DEFAULT_PARAMS, load_params

ALL = ("kneed", "springy_shin", "semi_telescopic", "semi_compass")
REPO = Path(__file__).resolve().parents[1]


def test_mechanism_list():
    assert tuple(MECHANISMS) == ALL


# ---- committed files ---------------------------------------------------------------------
@pytest.mark.parametrize("mech", ALL)
def test_committed_urdf_is_up_to_date(mech):
    path = REPO / "robots" / "urdf" / f"{mech}.urdf"
    assert urdf_path(mech) == path
    assert path.is_file(), f"{path} is missing: run `python -m biped.robots.generate`"
    committed = path.read_bytes()
    generated = urdf_string(load_params(), mech).encode()
    assert committed == generated, (
        f"{path} differs from urdf_string(load_params(), {mech!r}): "
        "run `python -m biped.robots.generate` to regenerate the committed URDFs"
    )


def test_urdf_string_is_deterministic_and_rejects_unknown():
    p = load_params()
    assert urdf_string(p, "kneed") == urdf_string(p, "kneed")
    with pytest.raises(ValueError, match="kneed"):
        urdf_string(p, "wheeled")


@pytest.mark.parametrize("mech", ALL)
def test_urdf_loads_in_pinocchio(mech):
    model = pin.buildModelFromUrdf(str(urdf_path(mech)))
    names = tuple(model.names[j] for j in range(1, model.njoints))
    assert names == joint_names(mech)
    expected = ["base_x", "base_z", "hip_left", "knee_left"]
    expected += ["shin_left"] if mech in SPRINGY else []
    expected += ["hip_right", "knee_right"] + (["shin_right"] if mech in SPRINGY else [])
    assert list(names) == expected
    assert model.nq == model.nv == len(expected)
    for toe in ("toe_left", "toe_right"):
        assert model.existFrame(toe), f"{mech}: no frame {toe}"
    assert abs(sum(i.mass for i in model.inertias) - 4.076) < 1e-12


# ---- second consumer: urdfdom's check_urdf -------------------------------------------------
def _check_urdf_binary() -> str | None:
    found = shutil.which("check_urdf")
    if found:
        return found
    beside = Path(sys.executable).parent / "check_urdf"
    return str(beside) if beside.is_file() else None


def _run_check_urdf(path: Path) -> subprocess.CompletedProcess:
    exe = _check_urdf_binary()
    if exe is None:
        pytest.skip("check_urdf (urdfdom, from the cmeel-urdfdom wheel) is not installed in this environment")
    return subprocess.run([exe, str(path)], capture_output=True, text=True, timeout=30)


@pytest.mark.parametrize("mech", ALL)
def test_check_urdf_accepts(mech):
    r = _run_check_urdf(urdf_path(mech))
    assert r.returncode == 0, f"check_urdf failed on {mech}:\n{r.stdout}\n{r.stderr}"
    assert "Successfully Parsed XML" in r.stdout
    assert "root Link: world" in r.stdout
    for link in ("torso", "toe_left", "toe_right"):
        assert link in r.stdout


def test_check_urdf_rejects_a_broken_file(tmp_path):
    """The consumer really checks: a joint whose parent link does not exist is refused."""
    text = urdf_string(load_params(), "kneed").replace('<parent link="thigh_left" />', '<parent link="nowhere" />')
    assert "nowhere" in text
    bad = tmp_path / "bad.urdf"
    bad.write_text(text)
    r = _run_check_urdf(bad)
    assert r.returncode != 0


# ---- third consumer: our own structural check with xml.etree ------------------------------
def _floats(s: str) -> list[float]:
    return [float(x) for x in s.split()]


def urdf_problems(text: str) -> list[str]:
    """Structural problems of a URDF; [] when valid."""
    problems: list[str] = []
    root = ET.fromstring(text)
    if root.tag != "robot" or not root.get("name"):
        problems.append("root element must be <robot name=...>")
    links = [l.get("name") for l in root.findall("link")]
    if len(set(links)) != len(links):
        problems.append(f"duplicate link names {links}")
    joints = root.findall("joint")
    jnames = [j.get("name") for j in joints]
    if len(set(jnames)) != len(jnames):
        problems.append(f"duplicate joint names {jnames}")
    children: list[str] = []
    for j in joints:
        name, kind = j.get("name"), j.get("type")
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None:
            problems.append(f"joint {name}: needs parent and child")
            continue
        p, c = parent.get("link"), child.get("link")
        for role, l in (("parent", p), ("child", c)):
            if l not in links:
                problems.append(f"joint {name}: {role} link {l!r} does not exist")
        if p == c:
            problems.append(f"joint {name}: parent == child")
        children.append(c)
        if kind not in ("revolute", "prismatic", "fixed", "continuous", "floating", "planar"):
            problems.append(f"joint {name}: unknown type {kind}")
        if kind in ("revolute", "prismatic"):
            axis = j.find("axis")
            if axis is None or axis.get("xyz") is None:
                problems.append(f"joint {name}: {kind} without axis")
            else:
                a = np.array(_floats(axis.get("xyz")))
                if a.shape != (3,) or abs(np.linalg.norm(a) - 1.0) > 1e-12:
                    problems.append(f"joint {name}: axis {a} is not a unit vector")
            lim = j.find("limit")
            if lim is None:
                problems.append(f"joint {name}: {kind} without limit")
            else:
                for attr in ("effort", "velocity"):
                    if lim.get(attr) is None:
                        problems.append(f"joint {name}: limit without {attr}")
                    elif float(lim.get(attr)) < 0:
                        problems.append(f"joint {name}: negative limit {attr}")
                lo, hi = float(lim.get("lower", "nan")), float(lim.get("upper", "nan"))
                if not lo < hi:
                    problems.append(f"joint {name}: limit lower {lo} !< upper {hi}")
    dup = sorted({c for c in children if children.count(c) > 1})
    if dup:
        problems.append(f"links that are child twice: {dup}")
    roots = [l for l in links if l not in children]
    if roots != ["world"]:
        problems.append(f"roots {roots}, expected exactly ['world']")
    if len(joints) != len(links) - 1:
        problems.append("not a tree: #joints != #links - 1")
    # every link reachable from the root (no cycle detached from it)
    parent_of = {j.find("child").get("link"): j.find("parent").get("link") for j in joints if j.find("child") is not None}
    for l in links:
        seen, cur = set(), l
        while cur in parent_of:
            if cur in seen:
                problems.append(f"cycle through {l}")
                break
            seen.add(cur)
            cur = parent_of[cur]
        else:
            if cur != "world":
                problems.append(f"link {l} does not hang from world")
    for link in root.findall("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        lname = link.get("name")
        mass = inertial.find("mass")
        if mass is None or not float(mass.get("value")) > 0:
            problems.append(f"link {lname}: mass must be positive")
        el = inertial.find("inertia")
        if el is None:
            problems.append(f"link {lname}: inertial without inertia")
            continue
        g = {k: float(el.get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        I = np.array(
            [[g["ixx"], g["ixy"], g["ixz"]], [g["ixy"], g["iyy"], g["iyz"]], [g["ixz"], g["iyz"], g["izz"]]]
        )
        ev = np.linalg.eigvalsh(I)
        if not np.all(ev > 0):
            problems.append(f"link {lname}: inertia not positive definite (eigenvalues {ev})")
        a, b, c = ev
        if not (a + b >= c and a + c >= b and b + c >= a):
            problems.append(f"link {lname}: principal moments {ev} violate the triangle inequality")
    return problems


@pytest.mark.parametrize("mech", ALL)
def test_urdf_structure(mech):
    text = urdf_path(mech).read_text()
    assert urdf_problems(text) == []
    root = ET.fromstring(text)
    assert sorted(j.get("name") for j in root.findall("joint") if j.get("type") != "fixed") == sorted(
        joint_names(mech)
    )
    links = {l.get("name") for l in root.findall("link")}
    assert {"world", "torso", "toe_left", "toe_right"} <= links


@pytest.mark.parametrize(
    "old, new, fragment",
    [
        ('<parent link="thigh_left" />', '<parent link="nowhere" />', "does not exist"),
        ('<child link="toe_right" />', '<child link="toe_left" />', "child twice"),
        ('<mass value="0.55" />', '<mass value="-0.55" />', "mass must be positive"),
        ('ixx="0.0025"', 'ixx="-0.0025"', "positive definite"),
        ('izz="1e-05"', 'izz="0.01"', "triangle"),
        ('<axis xyz="0.0 -1.0 0.0" />', "", "without axis"),
        ('effort="10.0" ', "", "without effort"),
        ('<link name="world" />', '<link name="world" /><link name="orphan" />', "roots"),
    ],
)
def test_structure_check_detects_defects(old, new, fragment):
    """The checker above is not vacuous: each kind of defect is reported."""
    text = urdf_string(load_params(), "kneed")
    assert old in text, old
    problems = urdf_problems(text.replace(old, new, 1))
    assert any(fragment in p for p in problems), problems


# ---- a user's own parameter file ------------------------------------------------------------
@pytest.fixture
def user_params(tmp_path) -> Path:
    text = DEFAULT_PARAMS.read_text()
    text, n1 = re.subn(r"(\[thigh\][^\[]*?\nlength = )0\.22", r"\g<1>0.30", text)
    text, n2 = re.subn(r"\nstiffness = 2000\.0", "\nstiffness = 5000.0", text)
    assert n1 == 1 and n2 == 1
    path = tmp_path / "mine.toml"
    path.write_text(text)
    p = load_params(path)
    assert p.thigh.length == 0.30 and p.springy_shin.stiffness == 5000.0 and p.shin.length == 0.22
    return path


def _joint_origin(text: str, joint: str) -> list[float]:
    j = [e for e in ET.fromstring(text).findall("joint") if e.get("name") == joint]
    assert len(j) == 1, joint
    return _floats(j[0].find("origin").get("xyz"))


@pytest.mark.parametrize("mech", ALL)
def test_user_params_file(user_params, mech):
    text = urdf_string(load_params(user_params), mech)
    assert "mine.toml" in text  # the generated-from comment names the source
    assert urdf_problems(text) == []
    for side in ("left", "right"):
        assert _joint_origin(text, f"knee_{side}")[2] == -0.30
    # the default file still says 0.22
    assert _joint_origin(urdf_path(mech).read_text(), "knee_left")[2] == -0.22
    bm = load_model(mech, params=user_params)
    knee = bm.model.getJointId("knee_left")
    assert abs(bm.model.jointPlacements[knee].translation[2] + 0.30) < 1e-15
    if mech in SPRINGY:
        assert [s.stiffness for s in bm.springs] == [5000.0, 5000.0]
        q = np.zeros(bm.nv)
        q[bm.idx("shin_left")] = 0.01
        assert abs(bm.spring_force(q, np.zeros(bm.nv))[bm.idx("shin_left")] + 50.0) < 1e-12
        assert abs(bm.spring_energy(q) - 0.25) < 1e-12
        assert [s.stiffness for s in load_model(mech).springs] == [2000.0, 2000.0]
    else:
        assert bm.springs == ()


def test_write_all(tmp_path):
    paths = write_all(load_params(), tmp_path / "sub")
    assert [p.name for p in paths] == [f"{m}.urdf" for m in ALL]
    for m, p in zip(ALL, paths):
        assert p.read_bytes() == urdf_path(m).read_bytes()


def test_generate_cli(tmp_path, user_params):
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "biped.robots.generate", "--out", str(out)],
        capture_output=True, text=True, timeout=60, cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    files = sorted(p.name for p in out.iterdir())
    assert files == sorted(f"{m}.urdf" for m in ALL)
    for m in ALL:
        assert (out / f"{m}.urdf").read_bytes() == urdf_path(m).read_bytes()
        assert str(out / f"{m}.urdf") in r.stdout
    # with a user's parameter file
    out2 = tmp_path / "out2"
    r = subprocess.run(
        [sys.executable, "-m", "biped.robots.generate", "--params", str(user_params), "--out", str(out2)],
        capture_output=True, text=True, timeout=60, cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert len(list(out2.glob("*.urdf"))) == 4
    assert _joint_origin((out2 / "kneed.urdf").read_text(), "knee_right")[2] == -0.30
