"""What a person watching sees: the scene with Franka's own link shapes, in a model used for drawing only.

The physics model draws the arm as the capsules and boxes it collides with. :func:`display_model` compiles the
same scene with the visual meshes of the Panda's links and hand (from gymnasium-robotics' Franka assets, so
nothing is downloaded) added as geoms that collide with nothing and weigh nothing, and the primitives they
replace made invisible. Joints, bodies and their frames are the physics model's, so a viewer copies the
physics state's joint positions, and the placement of the static bodies, into its own (:class:`Mirror`) and the
scene is drawn as it is; the physics, and so every learned result, stays as it was. Compiling the meshes costs
many times the physics scene's compile, which is why environments do not (docs/teleop.md).
"""

from __future__ import annotations

import importlib.util
from functools import cache
from pathlib import Path

import mujoco

from ula.errors import ViewerError

LINKS = ("link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand")
"""Arm bodies that get their mesh (the fingers keep their boxes)."""
COLOR = (0.95, 0.95, 0.97, 1.0)


def mesh_dir() -> Path:
    """The visual meshes of the Franka Panda that gymnasium-robotics ships (found without importing the package,
    which registers its own environments)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise ViewerError("the Panda's meshes come with gymnasium-robotics, which is not installed")
    return Path(spec.submodule_search_locations[0]) / "envs/assets/kitchen_franka/franka_assets/meshes/visual"


@cache
def _mesh_bytes() -> dict[str, bytes]:
    return {f"panda_{name}.stl": (mesh_dir() / f"{name}.stl").read_bytes() for name in LINKS}


def display_model(scene_xml: str | Path) -> mujoco.MjModel:
    """The scene of ``scene_xml`` with the Panda's visual meshes on its arm bodies (for viewers only)."""
    spec = mujoco.MjSpec.from_file(str(scene_xml))
    spec.assets = {**spec.assets, **_mesh_bytes()}
    for name in LINKS:
        body = spec.body(name)
        for geom in body.geoms:  # the collision primitive stays (a viewer may show collision groups), unseen
            geom.rgba[3] = 0.0
        mesh = spec.add_mesh()
        mesh.name, mesh.file = f"panda_{name}", f"panda_{name}.stl"
        geom = body.add_geom()
        geom.type, geom.meshname = mujoco.mjtGeom.mjGEOM_MESH, mesh.name
        geom.contype = geom.conaffinity = 0
        geom.density = 0.0
        geom.rgba = COLOR  # each mesh is in its link's frame, which is Franka's (the physics model's)
    return spec.compile()


class Mirror:
    """A display model's data kept at the pose of a physics model's data (same joints, so the same qpos).

    Args:
        model: the physics model.
        data: its data, which :meth:`sync` reads.
        scene_xml: the scene file the physics model was compiled from.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, scene_xml: str | Path) -> None:
        self.source_model, self.source = model, data
        self.model = display_model(scene_xml)
        if (self.model.nq, self.model.nbody) != (model.nq, model.nbody):
            raise ValueError(f"display model of {scene_xml} does not match the physics model")
        self.data = mujoco.MjData(self.model)
        self.sync()

    def sync(self) -> None:
        """Bring the display to the physics' pose, time and placement (static bodies move between episodes)."""
        self.model.body_pos[:] = self.source_model.body_pos
        self.model.body_quat[:] = self.source_model.body_quat
        self.data.qpos[:] = self.source.qpos
        self.data.time = self.source.time
        mujoco.mj_kinematics(self.model, self.data)
