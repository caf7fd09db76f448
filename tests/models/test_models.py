"""Generic model test (menagerie style): every MJCF compiles and steps under random controls
with zero MuJoCo warnings; conventions of the files; collision groups; the N-robot world."""

import warnings
import xml.etree.ElementTree as ET
from itertools import product

import mujoco
import numpy as np
import pytest

from covcomm.models import MODEL_DIR
from covcomm.sim.mujoco_world import MujocoWorld

XML_FILES = sorted(MODEL_DIR.glob("*.xml"))
ORDER = ["compiler", "option", "visual", "default", "asset", "worldbody", "actuator", "sensor"]


def assert_no_warnings(data: mujoco.MjData) -> None:
    counts = {
        name: int(data.warning[int(w)].number)
        for name, w in mujoco.mjtWarning.__members__.items()
        if name != "mjNWARNING"
    }
    assert not any(counts.values()), counts


def test_all_models_present() -> None:
    names = {p.name for p in XML_FILES}
    assert {"arena.xml", "diffdrive.xml", "access_point.xml", "scene.xml"} <= names


@pytest.mark.parametrize("path", XML_FILES, ids=lambda p: p.name)
def test_compiles_and_steps_without_warnings(path) -> None:
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    for step in range(500):  # 1 s
        if step % 5 == 0 and model.nu:
            data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
    assert_no_warnings(data)
    assert np.all(np.isfinite(data.qpos))


@pytest.mark.parametrize("path", XML_FILES, ids=lambda p: p.name)
def test_element_order(path) -> None:
    # compiler → (option, visual) → default → asset → worldbody → actuator → sensor
    tags = [e.tag for e in ET.parse(path).getroot() if e.tag in ORDER]
    assert tags == sorted(tags, key=ORDER.index), tags


def test_robot_parameters_live_in_the_mjcf() -> None:
    model = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "diffdrive.xml"))
    assert model.geom("chassis").size[0] == pytest.approx(0.035)
    assert model.geom("left_wheel").size[0] == pytest.approx(0.0205)
    axle = np.linalg.norm(model.body("left_wheel").pos - model.body("right_wheel").pos)
    assert axle == pytest.approx(0.053)
    assert model.site("lookahead").pos.tolist() == pytest.approx([0.03, 0.0, 0.0])
    for side in ("left", "right"):
        act = model.actuator(f"{side}_wheel")
        assert act.forcerange.tolist() == pytest.approx([-0.015, 0.015])
        assert act.ctrlrange.tolist() == pytest.approx([-40.0, 40.0])
        assert act.gainprm[0] == pytest.approx(0.01)  # kv, N·m·s/rad


def test_two_frictionless_casters() -> None:
    model = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "diffdrive.xml"))
    for name in ("caster_front", "caster_back"):
        g = model.geom(name)
        assert g.priority[0] == 1 and g.condim[0] == 1
        assert np.all(g.friction == 0)
    x = [model.geom(n).pos[0] for n in ("caster_front", "caster_back")]
    assert x[0] > 0 > x[1]


def test_default_classes() -> None:
    spec = mujoco.MjSpec.from_file(str(MODEL_DIR / "diffdrive.xml"))
    for name in ("wheel", "caster", "visual", "collision"):
        assert spec.find_default(name) is not None, name


def _collide(model: mujoco.MjModel, a: str, b: str) -> bool:
    ga, gb = model.geom(a), model.geom(b)
    return bool((ga.contype[0] & gb.conaffinity[0]) or (gb.contype[0] & ga.conaffinity[0]))


def test_collision_groups() -> None:
    world = MujocoWorld(2, access_points=[[1.0, 1.0]])
    m = world.model
    wheels = [f"robot0/{n}" for n in ("left_wheel", "right_wheel", "caster_front", "caster_back")]
    visuals = [f"robot0/{n}" for n in ("shell", "board", "heading", "left_tyre", "right_tyre")]
    for g in wheels:
        assert _collide(m, g, "floor")
        for other in ("robot1/chassis", "wall0", "ap0/mast", "robot1/left_wheel"):
            assert not _collide(m, g, other), (g, other)
    for other in ("robot1/chassis", "wall0", "wall2", "ap0/mast"):
        assert _collide(m, "robot0/chassis", other)
    for g, other in product(visuals, ["floor", "robot1/chassis", "wall0", "ap0/mast"]):
        assert not _collide(m, g, other)


def test_fourteen_robot_world_under_random_wheel_commands() -> None:
    world = MujocoWorld(14, access_points=[[0.6, 1.0], [1.4, 1.0]])
    angle = 2 * np.pi * np.arange(7) / 7
    ring = 0.2 * np.column_stack([np.cos(angle), np.sin(angle)])
    world.reset(np.vstack([ring + [0.6, 1.0], ring + [1.4, 1.0]]), np.tile(angle, 2))
    rng = np.random.default_rng(1)
    w_max = world.max_wheel_speed_radps
    for _ in range(100):  # 1 s in 10 ms pieces
        world.drive_wheels(rng.uniform(-w_max, w_max, (14, 2)), 0.01)
    assert not any(world.warning_counts().values()), world.warning_counts()
    assert np.all(np.isfinite(world.data.qpos))
    assert world.model.nu == 28 and world.model.nbody == 1 + 2 + 14 * 3


@pytest.mark.parametrize("timestep_s", [0.0005, 0.001, 0.002, 0.0025, 0.005])
def test_world_is_silent_at_every_valid_timestep(timestep_s, capfd) -> None:
    # diffdrive.xml states timestep 0.002; attaching it into a world of another timestep used
    # to print an "Attach conflict" warning per robot (45 lines for 14 robots) on stderr.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        world = MujocoWorld(14, access_points=[[0.6, 1.0], [1.4, 1.0]], timestep_s=timestep_s)
        angle = 2 * np.pi * np.arange(7) / 7
        ring = 0.2 * np.column_stack([np.cos(angle), np.sin(angle)])
        world.reset(np.vstack([ring + [0.6, 1.0], ring + [1.4, 1.0]]), np.tile(angle, 2))
        u = 0.1 * np.column_stack([np.cos(np.tile(angle, 2)), np.sin(np.tile(angle, 2))])
        for _ in range(20):
            world.advance(u, 0.01)
    assert world.model.opt.timestep == timestep_s
    assert not any(world.warning_counts().values()), world.warning_counts()
    out, err = capfd.readouterr()
    assert err == "" and out == ""


def _without_visuals(spec: mujoco.MjSpec) -> mujoco.MjModel:
    for g in [g for g in spec.geoms if g.contype == 0 and g.conaffinity == 0 and g.group == 2]:
        spec.delete(g)
    return spec.compile()


def test_visual_geoms_change_no_mass_and_no_contact() -> None:
    world = MujocoWorld(3, access_points=[[1.0, 1.0]])
    m = world.model
    visual = m.geom_group == 2
    assert visual.sum() >= 4 + 1 + 3 * 5  # walls, the mast, each robot's shell, board, ...
    assert np.all(m.geom_contype[visual] == 0) and np.all(m.geom_conaffinity[visual] == 0)
    # Collision geoms are hidden (group 3), so the viewer shows exactly the visual layer
    # (and the floor, group 0).
    colliding = (m.geom_contype | m.geom_conaffinity) != 0
    assert set(m.geom_group[colliding].tolist()) <= {0, 3}
    bare = _without_visuals(world.spec)
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_subtreemass"):
        np.testing.assert_array_equal(getattr(bare, field), getattr(m, field), err_msg=field)


def test_walls_and_masts_have_visual_twins() -> None:
    square = MujocoWorld(1, access_points=[[1.0, 1.0]], access_point_radius_m=0.04)
    hexagon = 1.0 + 0.9 * np.column_stack(
        [np.cos(np.arange(6) * np.pi / 3), np.sin(np.arange(6) * np.pi / 3)]
    )
    for world in (square, MujocoWorld(1, arena_vertices=hexagon, access_points=[[1.0, 1.0]])):
        m = world.model
        pairs = [(f"wall{k}", f"wall{k}_visual") for k in range(world.arena.vertices.shape[0])]
        for collision, visual in [*pairs, ("ap0/mast", "ap0/mast_visual")]:
            c, v = m.geom(collision), m.geom(visual)
            assert c.group[0] == 3 and v.group[0] == 2, (collision, visual)
            for field in ("type", "size", "pos", "quat"):
                np.testing.assert_array_equal(getattr(c, field), getattr(v, field), err_msg=field)
    assert square.model.geom("ap0/mast_visual").size[0] == 0.04


def test_floor_is_textured() -> None:
    model = mujoco.MjModel.from_xml_path(str(MODEL_DIR / "arena.xml"))
    material = model.geom("floor").matid[0]
    assert material >= 0
    rgb = model.mat_texid[material][int(mujoco.mjtTextureRole.mjTEXROLE_RGB)]
    assert rgb >= 0 and model.tex_height[rgb] > 1  # a texture, not a flat colour
