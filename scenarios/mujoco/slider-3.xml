<!-- Agent 3 of scenarios/mujoco-sliders.toml: a box of mass 0.5 kg on a slide joint along x
     with viscous damping 0.2 N s/m, pushed by a motor (force = ctrl). Its linear model in the
     scenario: x = [qpos; qvel], A = [[0, 1], [0, -0.2/0.5]], B = [[0], [1/0.5]].
     The sensors read x in order (agent/mujoco_plant.py). -->
<mujoco model="slider-3">
  <option timestep="0.001" integrator="RK4" gravity="0 0 0"/>
  <worldbody>
    <body name="slider" pos="0 1.2 0">
      <joint name="slide" type="slide" axis="1 0 0" damping="0.2"/>
      <geom name="box" type="box" size="0.1 0.1 0.1" mass="0.5" rgba="0.8 0.3 0.3 1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="push" joint="slide" gear="1"/>
  </actuator>
  <sensor>
    <jointpos name="position" joint="slide"/>
    <jointvel name="velocity" joint="slide"/>
  </sensor>
</mujoco>
