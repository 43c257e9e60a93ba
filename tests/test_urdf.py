"""The URDF importer (derive/model/urdf.py): the numbers it reads, and one line for each refusal."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from derive.model.robot import read_robot
from derive.model.urdf import UrdfError, import_urdf, wheel_left_out

DATA = Path(__file__).parent / "data" / "urdf"
BURGER = DATA / "burger.urdf"
PIONEER = DATA / "pioneer.urdf"
KOBUKI = DATA / "kobuki.urdf"


@pytest.fixture(scope="module")
def burger():
    return import_urdf(BURGER)


def _variant(tmp_path: Path, source: Path, old: str, new: str, count: int = 1) -> Path:
    text = source.read_text()
    assert text.count(old) >= count, old
    out = tmp_path / source.name
    out.write_text(text.replace(old, new, count))
    return out


def _refused(*args, **kwargs) -> str:
    with pytest.raises(UrdfError) as err:
        import_urdf(*args, **kwargs)
    message = str(err.value)
    assert "\n" not in message
    return message


def test_burger_numbers(burger):
    text, rep = burger
    v = rep.values
    assert rep.platform == "base_link"
    assert (rep.left, rep.right) == ("wheel_left_joint", "wheel_right_joint")
    assert v["wheels.half_track"] == pytest.approx(0.08, abs=1e-15)
    assert v["platform.axle_ahead"] == pytest.approx(0.032, abs=1e-15)  # 0 - (-0.032)
    assert v["wheels.radius"] == 0.033
    assert rep.radius_from == "wheel_left_link's collision cylinder"
    assert v["platform.mass"] == 8.2573504e-01
    assert v["wheels.mass"] == 2.8498940e-02
    assert v["platform.inertia"] == 2.0064271e-03  # inertial rpy 0: izz as written
    # the joint rotates the wheel's z axis (its spin axis) by roll -1.57 into the platform:
    # I_w is the link's izz; the vertical is u = Rx(-1.57)^T e_z = (0, sin(-1.57), cos(-1.57))
    # in the link frame, so I_m = iyy u_y^2 + 2 iyz u_y u_z + izz u_z^2 (+ ixx terms: u_x = 0)
    s, c = math.sin(-1.57), math.cos(-1.57)
    iyy, iyz, izz = 1.1192413e-05, -1.4400107e-11, 2.0712558e-05
    assert v["wheels.inertia_spin"] == pytest.approx(izz, rel=1e-12)
    assert v["wheels.inertia_diameter"] == pytest.approx(
        iyy * s * s + 2 * iyz * s * c + izz * c * c, rel=1e-12
    )
    for joint in (rep.left, rep.right):
        assert rep.tilt_deg[joint] == pytest.approx(math.degrees(math.pi / 2 - 1.57), rel=1e-9)
        assert round(rep.tilt_deg[joint], 3) == 0.046
        assert rep.axis_sign[joint] == 1.0
    assert "tilted 0.046 deg" in text


def test_burger_payloads_and_skipped(burger):
    text, rep = burger
    assert rep.payloads == ["caster_back_link", "base_scan"]
    assert rep.casters == ["caster_back_link"]
    doc = tomllib.loads(text)
    caster, lidar = doc["payload"]
    assert caster == pytest.approx({"mass": 0.005, "inertia": 0.001, "ahead": -0.049, "left": 0})
    assert lidar == pytest.approx({"mass": 0.114, "inertia": 0.001, "ahead": 0.0, "left": 0})
    assert any(s.startswith("imu_link") for s in rep.skipped)
    assert any(s.startswith("base_footprint") for s in rep.skipped)
    assert "rolling resistance is left out" in text
    assert "Imported from burger.urdf" in text


def test_burger_left_out_terms(burger):
    """The tilt's spin-yaw product: I_w sin(tilt) plus the products of inertia it turns into
    the vertical; it changes Mbar[v, omega] by 2 max|c| / r, about 1e-6 (issue 19)."""
    text, rep = burger
    spin = rep.values["wheels.inertia_spin"]
    tilt = math.radians(rep.tilt_deg[rep.left])
    c_max = rep.left_out["spin-yaw product of inertia"]
    assert spin * math.sin(tilt) < c_max < spin * math.sin(tilt) + 1e-8
    assert rep.mbar_bound[0][1] == pytest.approx(2 * c_max / 0.033)
    assert 1e-6 < rep.mbar_bound[0][1] < 2e-6
    assert "spin-yaw product of inertia" in text


def test_left_out_bound_is_tight():
    """wheel_left_out against a dense scan of the wheel angle, for a skewed tensor and axis."""
    rng = np.random.default_rng(19)
    A = rng.normal(size=(3, 3))
    I0 = A @ A.T * 1e-3
    axis = np.array([0.05, 0.99, 0.08])
    axis /= np.linalg.norm(axis)
    terms = wheel_left_out(I0, axis)
    c_max, change = terms.spin_yaw, terms.yaw_change
    ez = np.array([0.0, 0.0, 1.0])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    cs, ds = [], []
    for th in np.linspace(0, 2 * np.pi, 3601):
        R = np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K  # Rodrigues
        It = R @ I0 @ R.T
        cs.append(abs(ez @ It @ axis))
        ds.append(abs(ez @ It @ ez - ez @ I0 @ ez))
    assert max(cs) == pytest.approx(c_max, rel=1e-5)
    assert max(ds) <= change * (1 + 1e-12)
    assert max(ds) > 0.5 * change  # a bound, not a blanket


def test_imported_file_loads_as_a_robot(tmp_path, burger):
    text, rep = burger
    path = tmp_path / "burger.toml"
    path.write_text(text)
    rb = read_robot(path)
    assert rb.name == "turtlebot3_burger_like"
    assert rb.spin is not None and len(rb.payloads) == 1  # the caster and lidar combined
    assert rb.combined_count == 2
    d = rb.defaults
    assert d["L"] == 0.08 and d["r"] == 0.033 and d["d"] == pytest.approx(0.032)
    # caster 0.005 kg at x = -0.049, lidar 0.114 kg at x = 0: one body of 0.119 kg
    assert d["m_p1"] == pytest.approx(0.119) and d["x_p1"] == pytest.approx(-0.049 * 0.005 / 0.119)
    for field_name, value in rep.values.items():
        param = next(p for p in rb.params if p.field == field_name)
        assert param.default == pytest.approx(value, rel=1e-11)


def test_pioneer_offset_centre_of_mass_and_payloads(tmp_path):
    text, rep = import_urdf(PIONEER)
    v = rep.values
    assert v["platform.axle_ahead"] == pytest.approx(0.1)  # C_c 0.1 m behind the axle
    assert v["wheels.half_track"] == pytest.approx(0.165)
    assert v["wheels.radius"] == 0.0975
    assert v["wheels.inertia_spin"] == 0.0023766 and v["wheels.inertia_diameter"] == 0.0012823
    assert rep.axis_sign == {"left_wheel_joint": 1.0, "right_wheel_joint": -1.0}
    assert rep.tilt_deg == {"left_wheel_joint": 0.0, "right_wheel_joint": 0.0}
    assert rep.mbar_bound == ((0.0, 0.0), (0.0, 0.0))
    assert "left out: nothing" in text
    doc = tomllib.loads(text)
    by_link = dict(zip(rep.payloads, doc["payload"], strict=True))
    # two fixed joints deep, yawed 0.3 rad: izz is unchanged by a yaw
    assert by_link["battery"] == pytest.approx(
        {"mass": 2.1, "inertia": 0.005, "ahead": -0.04, "left": 0.06}
    )
    # rolled by pi/2: the link's y axis is the vertical
    assert by_link["caster_wheel"]["inertia"] == pytest.approx(0.000063)
    assert by_link["caster_wheel"]["ahead"] == pytest.approx(-0.125)
    # hangs from base_footprint, the platform's parent
    assert by_link["front_sonar"]["ahead"] == pytest.approx(0.24)
    assert set(rep.casters) == {"caster_swivel", "caster_wheel"}
    path = tmp_path / "p.toml"
    path.write_text(text)
    assert len(read_robot(path).payloads) == 1 and read_robot(path).combined_count == 4


def test_kobuki_centre_of_mass_ahead_of_the_axle(tmp_path):
    """Kobuki: C_c 0.01 m ahead of the axle, so the axle midpoint lies behind it, d < 0 (issue
    31, item 3: it was refused); the robot file keeps the sign and reads back."""
    text, rep = import_urdf(KOBUKI)
    v = rep.values
    assert v["platform.axle_ahead"] == pytest.approx(-0.01, abs=1e-15)
    assert v["wheels.half_track"] == pytest.approx(0.115) and v["wheels.radius"] == 0.0352
    assert rep.tilt_deg == {"wheel_left_joint": 0.0, "wheel_right_joint": 0.0}
    assert set(rep.payloads) == {"caster_front_link", "caster_back_link", "gyro_link"}
    path = tmp_path / "kobuki.toml"
    path.write_text(text)
    rb = read_robot(path)
    assert rb.defaults["d"] == pytest.approx(-0.01)
    assert next(q for q in rb.params if q.name == "d").check == ""


def test_platform_inertia_is_rotated_into_the_platform_frame(tmp_path):
    """A pitch of pi/2 on the inertial frame turns the tensor's x axis into the vertical."""
    src = _variant(
        tmp_path,
        PIONEER,
        '<origin xyz="-0.1 0 0.08" rpy="0 0 0"/>\n      <mass value="6.5"/>',
        '<origin xyz="-0.1 0 0.08" rpy="0 1.5707963267948966 0"/>\n      <mass value="6.5"/>',
    )
    _, rep = import_urdf(src)
    assert rep.values["platform.inertia"] == pytest.approx(0.109, rel=1e-12)


def test_refuses_not_xml(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    assert "not XML" in _refused(bad)


def test_refuses_not_urdf(tmp_path):
    bad = tmp_path / "model.sdf"
    bad.write_text("<sdf version='1.6'><model name='m'/></sdf>")
    assert "not a URDF: root element <sdf>" in _refused(bad)


def test_refuses_xacro():
    msg = _refused(DATA / "burger_xacro.urdf.xacro")
    assert "run xacro first" in msg and "<xacro:property>" in msg


@pytest.mark.parametrize(
    ("old", "new", "shown"),
    [
        ('radius="0.033"/></geometry>', 'radius="${r}"/></geometry>', "${r}"),
        ('<link name="imu_link"/>', '<link name="imu_link"><xacro:foo/></link>', "<xacro:foo>"),
        ('<link name="imu_link"/>', '<link name="$(arg prefix)imu_link"/>', "$(arg prefix)"),
    ],
)
def test_refuses_xacro_in_the_parsed_xml(tmp_path, old, new, shown):
    """What xacro expands, in an element or an attribute (not in a comment), is refused."""
    source = DATA / "burger_expanded.urdf"
    text = source.read_text()
    variant = tmp_path / "v.urdf"
    assert old in text, old
    variant.write_text(text.replace(old, new, 1))
    msg = _refused(variant)
    assert "run xacro first" in msg and shown in msg


def test_xacro_expanded_file_with_comments_imports(burger):
    """xacro's output: its banner, xmlns:xacro on <robot> and the source's commented
    <xacro:include .../>, ${...} and $(find ...) lines inside comments. The raw text holds
    all of them (the old text search refused it); the parsed XML holds none."""
    text = (DATA / "burger_expanded.urdf").read_text()
    assert "<!-- <xacro:include" in text and "${" in text and "xmlns:xacro" in text
    got, rep = import_urdf(DATA / "burger_expanded.urdf")
    assert rep.values == burger[1].values

    def body(toml: str) -> list[str]:  # the numbers, not the header naming the source
        return [x for x in toml.splitlines() if not x.startswith(("#", "description"))]

    assert body(got) == body(burger[0])


def test_pypi_xacro_output_imports(tmp_path, burger):
    """PyPI's standalone xacro expands a macro file written like the TurtleBot3 sources (a
    commented include survives the expansion); the result imports as burger.urdf does."""
    xacro = pytest.importorskip("xacro", reason="xacro (pip install xacro, the test extra)")
    out = tmp_path / "burger.urdf"
    out.write_text(xacro.process_file(str(DATA / "burger_macro.urdf.xacro")).toprettyxml())
    assert "<!-- <xacro:include" in out.read_text()
    _, rep = import_urdf(out)
    assert rep.values == burger[1].values
    assert (rep.left, rep.right) == ("wheel_left_joint", "wheel_right_joint")


@pytest.mark.parametrize("wheels", [None, "front_left_wheel_joint,front_right_wheel_joint"])
def test_refuses_a_skid_steer_in_one_line(wheels):
    """Husky-like (four wheels, two per side): one line that says what it is and why the
    model does not hold, even when --wheels picks two (issue 31, item 4)."""
    msg = _refused(DATA / "four_wheels.urdf", wheels=wheels)
    assert "a skid-steer robot (4 wheel joints" in msg and "slip sideways" in msg
    assert "rolling constraint" in msg and "not supported" in msg
    for name in ("front_left", "front_right", "rear_left", "rear_right"):
        assert f"{name}_wheel_joint" in msg


def test_three_wheels_on_a_line_are_not_a_skid_steer(tmp_path):
    """Two wheels on one side at the same place along the heading are not a skid-steer: the
    count is refused as before, naming the joints and --wheels."""
    src = _variant(tmp_path, DATA / "four_wheels.urdf", 'xyz="-0.256 0.285', 'xyz="0.256 0.285')
    msg = _refused(src)
    assert "skid-steer" not in msg and "found 4 drivable wheel joints" in msg


def test_refuses_wheels_given_right_first():
    msg = _refused(BURGER, wheels="wheel_right_joint,wheel_left_joint")
    assert "give the left wheel's joint first" in msg


def test_refuses_unknown_wheel_joint():
    msg = _refused(BURGER, wheels="wheel_left_joint,nope")
    assert "--wheels nope: no such joint" in msg and "wheel_right_joint" in msg


def test_refuses_asymmetric_wheels(tmp_path):
    src = _variant(tmp_path, BURGER, 'xyz="0.0 -0.080 0.023"', 'xyz="0.0 -0.070 0.023"')
    msg = _refused(src)
    assert "not symmetric about the heading axis" in msg
    assert "left 0.08" in msg and "left -0.07" in msg


def test_refuses_wheels_off_one_axle(tmp_path):
    src = _variant(tmp_path, BURGER, 'xyz="0.0 -0.080 0.023"', 'xyz="0.01 -0.080 0.023"')
    msg = _refused(src)
    assert "not symmetric" in msg and "ahead 0.042" in msg


def test_refuses_no_radius_and_takes_wheel_radius(tmp_path):
    src = _variant(
        tmp_path,
        BURGER,
        '<cylinder length="0.018" radius="0.033"/>',
        '<box size="0.06 0.06 0.018"/>',
        2,
    )
    msg = _refused(src)
    assert "'wheel_left_link' has no cylinder" in msg and "--wheel-radius" in msg
    text, rep = import_urdf(src, wheel_radius=0.034)
    assert rep.values["wheels.radius"] == 0.034 and rep.radius_from == "--wheel-radius"
    assert "radius from --wheel-radius" in text


def test_refuses_steered_wheels():
    msg = _refused(DATA / "carlike.urdf")
    assert (
        "steered by joint 'front_left_steer_joint'" in msg and "python -m derive.wheels.urdf" in msg
    )


def test_refuses_a_tilted_axis_unless_allowed(tmp_path):
    src = _variant(
        tmp_path,
        BURGER,
        'xyz="0.0 0.08 0.023" rpy="-1.57 0 0"',
        'xyz="0.0 0.08 0.023" rpy="-1.40 0 0"',
    )
    msg = _refused(src)
    assert "'wheel_left_joint'" in msg and "9.79 deg from the lateral" in msg
    assert "--allow-tilt" in msg
    # allowed: imported, with the tilt stated; the two wheels then differ in I_m, refused
    msg = _refused(src, allow_tilt=True)
    assert "wheel I_m differs" in msg


def test_allow_tilt_imports_when_both_wheels_tilt_alike(tmp_path):
    src = _variant(
        tmp_path, BURGER, 'rpy="-1.57 0 0"/>\n    <axis', 'rpy="-1.40 0 0"/>\n    <axis', 2
    )
    text, rep = import_urdf(src, allow_tilt=True)
    assert rep.tilt_deg[rep.left] == pytest.approx(math.degrees(math.pi / 2 - 1.40))
    assert "tilted 9.786 deg" in text
    assert rep.mbar_bound[0][1] > 1e-5  # the spin-yaw product grows with the tilt


def test_refuses_a_malformed_number(tmp_path):
    src = _variant(tmp_path, BURGER, '<mass value="0.005"/>', '<mass value="heavy"/>')
    msg = _refused(src)
    assert "malformed URDF" in msg and "heavy" in msg


def test_refuses_a_platform_without_inertia():
    msg = _refused(BURGER, platform="base_footprint")
    assert "platform link 'base_footprint' has no <inertial>" in msg


def test_refuses_missing_file(tmp_path):
    assert "no such file" in _refused(tmp_path / "none.urdf")


def test_refuses_a_negative_mass(tmp_path):
    src = _variant(tmp_path, BURGER, '<mass value="0.114"/>', '<mass value="-0.114"/>')
    assert "'base_scan': mass = -0.114: must be > 0" in _refused(src)


def test_header_lists_options_and_parser_warnings(tmp_path, capsys):
    src = _variant(
        tmp_path, BURGER, '<link name="imu_link"/>', '<link name="imu_link"><sensor_x/></link>'
    )
    text, rep = import_urdf(src, wheel_radius=0.04, allow_tilt=True)
    assert rep.options == ["--wheel-radius 0.04", "--allow-tilt"]
    assert "# options: --wheel-radius 0.04 --allow-tilt." in text
    assert any("sensor_x" in w for w in rep.warnings) and "parser warnings" in text
    assert capsys.readouterr().err == ""  # collected, not written to stderr
    assert rep.values["wheels.radius"] == 0.033  # the cylinder wins over --wheel-radius


P3DX = DATA / "p3dx_caster.urdf"


def test_p3dx_swivel_caster_is_a_passive_support(tmp_path):
    """The swivel caster (a continuous joint about the vertical, a wheel below it, no
    transmission) is no steered wheel: the robot is differential drive, the caster's links
    are payloads at joint angles 0, and the header states what that leaves out (issue 31,
    item 2)."""
    text, rep = import_urdf(P3DX)
    assert (rep.left, rep.right) == ("left_wheel_joint", "right_wheel_joint")
    assert rep.platform == "base_link"  # the wheels hang from hubs fixed to it
    (caster,) = rep.passive_casters
    assert (caster.swivel, caster.wheel) == ("base_swivel_joint", "swivel_hubcap_joint")
    assert caster.mass == pytest.approx(0.3) and caster.trail == pytest.approx(0.026)
    assert caster.at == pytest.approx((-0.085, 0.0))  # swivel at x = -0.185, C_c at -0.1
    doc = tomllib.loads(text)
    by_link = dict(zip(rep.payloads, doc["payload"], strict=True))
    assert by_link["center_hubcap"]["ahead"] == pytest.approx(-0.111)  # 0.026 behind it
    assert by_link["center_hubcap"]["inertia"] == pytest.approx(0.000063)
    assert "passive caster: swivel base_swivel_joint" in text
    assert "at most 0.0156 kg m" in text  # 2 m trail, the first moment's change bound
    # the same caster driven (its swivel in a ros2_control block) is a steered wheel: refused
    driven = _variant(
        tmp_path,
        P3DX,
        '<transmission name="left_wheel_trans">',
        '<ros2_control name="s" type="system"><joint name="base_swivel_joint">'
        '<command_interface name="velocity"/></joint></ros2_control>\n'
        '  <transmission name="left_wheel_trans">',
    )
    assert "steered by joint 'base_swivel_joint'" in _refused(driven)


def test_p3dx_links_fixed_to_a_wheel_are_merged_into_it():
    """A hubcap fixed to each wheel 0.02 m outboard is part of the wheel: 0.55 kg, spin
    inertia about the axle summed, inertia_diameter the effective one that keeps the wheel's
    kinetic energy with its mass at the joint origin."""
    _, rep = import_urdf(P3DX)
    assert rep.merged == {
        "left_wheel_joint": ["p3dx_left_hubcap"],
        "right_wheel_joint": ["p3dx_right_hubcap"],
    }
    v = rep.values
    assert v["wheels.mass"] == pytest.approx(0.55)
    assert v["wheels.inertia_spin"] == pytest.approx(0.0023766 + 0.00004)
    L, delta = 0.165, 0.05 * 0.02 / 0.55  # the composite centre, outboard of the joint
    about_centre = 0.0012823 + 0.5 * delta**2 + 0.00002 + 0.05 * (0.02 - delta) ** 2
    expected = about_centre + 0.55 * ((L + delta) ** 2 - L**2)
    assert v["wheels.inertia_diameter"] == pytest.approx(expected, rel=1e-12)
    # the yaw inertia of both wheels about C_0 is the URDF's: 2 (I_m + m L^2)
    urdf_yaw = 2 * (0.0012823 + 0.5 * L**2 + 0.00002 + 0.05 * (L + 0.02) ** 2)
    assert 2 * (v["wheels.inertia_diameter"] + 0.55 * L**2) == pytest.approx(urdf_yaw, rel=1e-12)


def test_limits_are_read_from_the_wheel_joints(tmp_path):
    text, rep = import_urdf(P3DX)
    assert rep.limits == {"torque": 1.2, "wheel_speed": 12.0}
    path = tmp_path / "p3dx.toml"
    path.write_text(text)
    assert dict(read_robot(path).limits) == {"torque": 1.2, "wheel_speed": 12.0}
    _, burger = import_urdf(BURGER)
    assert burger.limits == {}  # no <limit> on its wheel joints


def test_a_caster_wheel_off_its_axle_is_still_refused(tmp_path):
    src = _variant(
        tmp_path,
        P3DX,
        '<origin xyz="0 0.02 0" rpy="0 0 0"/>\n  </joint>\n  <link name="p3dx_left_hubcap">',
        '<origin xyz="0 0.02 0.01" rpy="0 0 0"/>\n  </joint>\n  <link name="p3dx_left_hubcap">',
    )
    assert "off its axle" in _refused(src)


def test_a_swivel_without_trail_is_a_steered_wheel(tmp_path):
    """A continuous vertical joint with its wheel right under it (no trail: it cannot align
    itself) is steering, not a caster: refused as a steered wheel."""
    src = _variant(
        tmp_path,
        P3DX,
        '<origin xyz="-0.026 0 -0.03" rpy="0 0 0"/>',
        '<origin xyz="0 0 -0.03" rpy="0 0 0"/>',
    )
    assert "steered by joint 'base_swivel_joint'" in _refused(src)
