"""The MuJoCo bodies of a run in Rerun's 3D view, beside the plots (docs/rerun.md).

For every agent whose plant is a MuJoCo model (`adapter = "mujoco:FILE.xml"`) the recorder
poses that model's bodies from the agent's telemetry: x = [qpos; qvel] (the adapter's
contract, agent/mujoco_plant.py), forward kinematics (`mj_kinematics`) gives each body's
world position and orientation. Entities:

    bodies/agent_<i>/<body>        Transform3D per step (translation, quaternion)
    bodies/agent_<i>/<body>/geom_<g>  Boxes3D / Points3D, static (the body's geoms)

MuJoCo is imported only when a scenario has such an agent; without the package the 3D
view is left out, said once on stderr.
"""
from __future__ import annotations

import sys

import numpy as np

PREFIX = "mujoco:"
ROOT = "bodies"


class MujocoBodies:
    """Kinematic replicas of the agents' MuJoCo models (one per agent that has one)."""

    def __init__(self, bundles: dict):
        self.models = {}
        paths = {i: b.adapter[len(PREFIX):] for i, b in bundles.items() if getattr(b, "adapter", "").startswith(PREFIX)}
        if not paths:
            return
        try:
            import mujoco
        except ImportError:
            print("cornet recorder: mujoco is not installed: the 3D view of the bodies is left out "
                  "(pip install -e '.[mujoco]')", file=sys.stderr)
            return
        self.mj = mujoco
        for i, path in paths.items():
            m = mujoco.MjModel.from_xml_path(path)
            self.models[i] = (m, mujoco.MjData(m))

    def __bool__(self) -> bool:
        return bool(self.models)

    def log_static(self, rec, rr) -> None:
        """The geoms of every body, once."""
        mj = getattr(self, "mj", None)
        for i, (m, _) in self.models.items():
            for g in range(m.ngeom):
                body = int(m.geom_bodyid[g])
                if body == 0:
                    continue
                path = f"{self._body_path(i, m, body)}/geom_{g}"
                rgba = (np.clip(m.geom_rgba[g], 0, 1) * 255).astype(np.uint8)
                center = m.geom_pos[g]
                if m.geom_type[g] == mj.mjtGeom.mjGEOM_BOX:
                    rec.log(path, rr.Boxes3D(half_sizes=[m.geom_size[g]], centers=[center], colors=[rgba],
                                             fill_mode="solid", labels=[f"agent {i}"]), static=True)
                else:             # other shapes: a sphere-like marker of the geom's bounding radius
                    rec.log(path, rr.Points3D([center], radii=[float(m.geom_rbound[g])], colors=[rgba],
                                              labels=[f"agent {i}"]), static=True)

    def send(self, rec, rr, agent_id: int, times: list, x: np.ndarray) -> None:
        """Pose agent `agent_id`'s bodies for the rows x (steps, n) of telemetry."""
        if agent_id not in self.models:
            return
        m, d = self.models[agent_id]
        nq = m.nq
        pos = np.zeros((x.shape[0], m.nbody, 3))
        quat = np.zeros((x.shape[0], m.nbody, 4))
        for r in range(x.shape[0]):
            d.qpos[:] = x[r, :nq]
            self.mj.mj_kinematics(m, d)
            pos[r], quat[r] = d.xpos, d.xquat
        for body in range(1, m.nbody):
            # MuJoCo quaternions are (w, x, y, z); Rerun's are (x, y, z, w)
            q = quat[:, body][:, [1, 2, 3, 0]]
            rec.send_columns(self._body_path(agent_id, m, body), indexes=times,
                             columns=rr.Transform3D.columns(translation=pos[:, body].copy(), quaternion=q.copy()))

    def _body_path(self, i: int, m, body: int) -> str:
        name = self.mj.mj_id2name(m, self.mj.mjtObj.mjOBJ_BODY, body) or f"body_{body}"
        return f"{ROOT}/agent_{i}/{name}"
