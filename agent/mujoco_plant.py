"""A MuJoCo model behind the adapter protocol (`plant = "mujoco:FILE.xml"`; extra `mujoco`).

The contract between the MJCF and the agent's linear model (docs/plants.md):

* the model's state x is [qpos; qvel] (nq + nv = n) and its input u is ctrl (nu = m);
* the model's sensors, in order, read x (sensordata has n entries: e.g. a `jointpos` and a
  `jointvel` sensor per slide joint): y_s = Cs s + Cw w and y_d = Cd s with s = sensordata;
* the individual exosystem w (an agent's offset, a reference generator, not physics) is
  evolved exactly by the adapter, w[k+1] = Sd w[k];
* one control period dt is dt / timestep engine steps with ctrl held (the MJCF's timestep
  must divide dt).

Measurement noise, saturation and input disturbance are applied as for every plant
(agent/plant.py `PlantEffects`); `mismatch` does not apply (the engine is the plant).
Ground truth for telemetry is (qpos, qvel) and w.
"""
from __future__ import annotations

import numpy as np

from shared.bundle import AgentBundle
from shared.errors import ScenarioError

from .plant import PlantEffects


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise ScenarioError("the MuJoCo adapter needs the mujoco package: pip install -e '.[mujoco]'") from None
    return mujoco


class MujocoPlant:
    def __init__(self, bundle: AgentBundle, options, path: str):
        mj = _mujoco()
        self.mj = mj
        b = bundle
        self.b = b
        try:
            self.model = mj.MjModel.from_xml_path(path)
        except (ValueError, OSError) as exc:
            raise ScenarioError(f"agent {b.agent_id}: MJCF {path}: {exc}") from None
        m = self.model
        if b.integrator:
            m.opt.integrator = getattr(mj.mjtIntegrator, "mjINT_" + b.integrator.upper())
        who = f"agent {b.agent_id}: MJCF {path}"
        if m.nq + m.nv != b.n:
            raise ScenarioError(f"{who}: nq + nv = {m.nq} + {m.nv} but the agent's model has n = {b.n} states "
                                f"(x must be [qpos; qvel])")
        if m.nu != b.m:
            raise ScenarioError(f"{who}: {m.nu} actuator(s) but the agent's model has m = {b.m} input(s)")
        if m.nsensordata != b.n:
            raise ScenarioError(f"{who}: the sensors give {m.nsensordata} value(s); the adapter needs n = {b.n} "
                                f"(one per state of x, in order)")
        ratio = b.dt / m.opt.timestep
        self.substeps = int(round(ratio))
        if self.substeps < 1 or abs(ratio - self.substeps) > 1e-9 * ratio:
            raise ScenarioError(f"{who}: timestep {m.opt.timestep:g} s does not divide the control period dt = {b.dt:g} s")
        self.data = mj.MjData(m)
        self.data.qpos[:] = b.x_init[:m.nq]
        self.data.qvel[:] = b.x_init[m.nq:]
        mj.mj_forward(m, self.data)
        self.effects = PlantEffects(b)
        self.w = np.array(b.w_init, dtype=float)
        self._wn = np.zeros_like(self.w)
        self.x = np.zeros(b.n)
        self._tmp_p1 = np.zeros(b.p1)

    @property
    def integrator(self) -> str:
        return self.mj.mjtIntegrator(self.model.opt.integrator).name.removeprefix("mjINT_")

    def measure(self, k: int, y_s: np.ndarray, y_d: np.ndarray) -> bool:
        b, s = self.b, self.data.sensordata     # sensors of the current state (mj_forward ran last)
        np.matmul(b.Cs, s, out=y_s)
        if b.q:
            np.matmul(b.Cw, self.w, out=self._tmp_p1)
            np.add(y_s, self._tmp_p1, out=y_s)
        np.matmul(b.Cd, s, out=y_d)
        self.effects.corrupt(y_s, y_d)
        return True

    def actuate(self, k: int, u: np.ndarray) -> None:
        mj, m, d = self.mj, self.model, self.data
        d.ctrl[:] = self.effects.applied(u)
        for _ in range(self.substeps):
            mj.mj_step(m, d)
        mj.mj_forward(m, d)          # sensors of the new state (mj_step computes them before integrating)
        if self.b.q:
            np.matmul(self.b.Sd, self.w, out=self._wn)
            self.w, self._wn = self._wn, self.w

    def truth(self):
        nq = self.model.nq
        self.x[:nq] = self.data.qpos
        self.x[nq:] = self.data.qvel
        return self.x, self.w

    def close(self) -> None:
        return None
