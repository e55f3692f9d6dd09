"""The display model: the Panda's link meshes for viewers, the physics untouched."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from ula import envs
from ula.envs.display import LINKS, Mirror


@pytest.mark.parametrize("name", ["opening", "pushing"])
def test_the_display_draws_meshes_where_the_physics_bodies_are(name):
    env = envs.make(name).unwrapped
    env.reset(seed=3)
    mirror = Mirror(env.model, env.data, env.scene_xml)
    model, data = mirror.model, mirror.data
    assert env.model.nmesh == 0 and model.nmesh == len(LINKS)  # the physics keeps its primitives
    for _ in range(5):
        env.step(env.action_space.sample())
    mirror.sync()
    mujoco.mj_kinematics(env.model, env.data)  # (after a step, data.xpos is of the step's start)
    np.testing.assert_allclose(data.xpos, env.data.xpos, atol=1e-12)  # every body, arm and objects
    np.testing.assert_allclose(data.xquat, env.data.xquat, atol=1e-12)
    for link in LINKS:
        body = model.body(link).id
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
        mesh = [g for g in geoms if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
        shapes = [g for g in geoms if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH]
        assert len(mesh) == 1 and model.geom_contype[mesh[0]] == model.geom_conaffinity[mesh[0]] == 0
        assert all(model.geom_rgba[g][3] == 0.0 for g in shapes)  # the capsules are not drawn
        # The mesh sits on its link: its centre within 8 cm of the collision shape's (a link frame turned by a
        # quarter turn would put it 10-30 cm away).
        assert np.linalg.norm(data.geom_xpos[mesh[0]] - data.geom_xpos[shapes[0]]) < 0.08, link
    env.close()


def test_the_mirror_follows_a_new_placement():
    env = envs.make("opening").unwrapped
    env.reset(seed=0)
    mirror = Mirror(env.model, env.data, env.scene_xml)
    cabinet = env.model.body("cabinet").id
    before = mirror.data.xpos[cabinet].copy()
    env.reset(seed=1)  # another placement moves the cabinet in the physics model
    mirror.sync()
    np.testing.assert_allclose(mirror.data.xpos[cabinet], env.data.xpos[cabinet], atol=1e-12)
    assert np.linalg.norm(mirror.data.xpos[cabinet] - before) > 1e-3
    env.close()
