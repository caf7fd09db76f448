<!--
  The Robotarium's GTernal (preset "gternal"; sources in README.md in this folder): gritsbot.xml
  with the numbers of the Robotarium's simulator V2 (rps/robotarium_abc.py): body diameter 0.11
  (chassis radius 0.055), wheel radius 0.016, base (wheel separation) 0.11, top speed 0.2 m/s,
  i.e. a wheel speed limit of 0.2 / 0.016 = 12.5 rad/s. The mass (0.242 kg) and the motor torque limit (0.01 N·m, near the tyres' friction limit
  at μ = 1, as in diffdrive.xml) are assumptions: the sources cited do not publish them.

  Frame: the chassis body origin is the axle centre c, at wheel-axle height; x forward, y left,
  z up. The site `lookahead` is the controlled point p = c + d (cos θ, sin θ), d = 0.05 m (the
  Robotarium's projection distance).
-->
<mujoco model="gternal">
  <compiler angle="radian" autolimits="true"/>

  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <default class="gternal">
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0"/>
      </default>
      <default class="collision">
        <geom group="3" contype="2" conaffinity="3" friction="0.3 0.005 0.0001" solref="0.004 0.7"/>
      </default>
      <default class="wheel">
        <!-- armature: gear-reflected rotor inertia (kg·m²). Without it the light wheel spins
             up faster than friction can follow and slips 0.46 m/s at full torque. -->
        <joint type="hinge" axis="0 1 0" damping="0" armature="2e-5"/>
        <geom type="sphere" size="0.016" mass="0.01" group="3" contype="0" conaffinity="1"
          condim="3" friction="1 0.005 0.0001"/>
        <default class="wheel_visual">
          <geom type="cylinder" size="0.016 0.003" euler="1.5707963267948966 0 0" contype="0"
            conaffinity="0" group="2" mass="0" material="tyre"/>
        </default>
      </default>
      <!-- Ball casters: frictionless (priority=1 makes the caster's friction=0 and condim=1
           win over the floor's); solref 0.03 (softer than the default 0.02) so that the two
           casters carry about half the weight at rest, leaving the tyres their traction. -->
      <default class="caster">
        <geom type="sphere" size="0.005" mass="0.001" group="3" contype="0" conaffinity="1"
          condim="1" priority="1" friction="0 0 0" solref="0.03 1" material="caster"/>
      </default>
      <!-- Velocity servo: torque = kv (ctrl − ω), clipped to ±0.01 N·m; ctrl is ω in rad/s,
           within ±12.5 (0.2 m/s at the wheel radius 0.016). -->
      <default class="wheel_motor">
        <velocity kv="0.01" ctrlrange="-12.5 12.5" forcerange="-0.01 0.01"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="shell" rgba="0.85 0.85 0.80 1"/>
    <material name="board" rgba="0.15 0.45 0.20 1"/>
    <material name="tyre" rgba="0.10 0.10 0.10 1"/>
    <material name="caster" rgba="0.60 0.60 0.60 1"/>
    <material name="marker" rgba="0.90 0.20 0.10 1"/>
  </asset>

  <worldbody>
    <body name="chassis" childclass="gternal" pos="0 0 0.016">
      <freejoint name="root"/>
      <!-- Collision: one vertical cylinder, radius 0.055 (the body radius), 0.05 tall, its
           bottom 6 mm above the floor. -->
      <geom name="chassis" class="collision" type="cylinder" size="0.055 0.025" pos="0 0 0.015"
        mass="0.22"/>
      <geom name="shell" class="visual" type="cylinder" size="0.055 0.0245" pos="0 0 0.015"
        material="shell"/>
      <geom name="board" class="visual" type="cylinder" size="0.054 0.001" pos="0 0 0.041"
        material="board"/>
      <geom name="heading" class="visual" type="box" size="0.02 0.004 0.0015"
        pos="0.03 0 0.0425" material="marker"/>
      <!-- Two casters: one alone tips the robot when it brakes. -->
      <geom name="caster_front" class="caster" pos="0.04 0 -0.011"/>
      <geom name="caster_back" class="caster" pos="-0.04 0 -0.011"/>
      <site name="lookahead" pos="0.05 0 0" size="0.004" rgba="1 0.2 0.1 1" group="1"/>
      <body name="left_wheel" pos="0 0.055 0">
        <joint name="left_wheel" class="wheel"/>
        <geom name="left_wheel" class="wheel"/>
        <geom name="left_tyre" class="wheel_visual"/>
      </body>
      <body name="right_wheel" pos="0 -0.055 0">
        <joint name="right_wheel" class="wheel"/>
        <geom name="right_wheel" class="wheel"/>
        <geom name="right_tyre" class="wheel_visual"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="left_wheel" class="wheel_motor" joint="left_wheel"/>
    <velocity name="right_wheel" class="wheel_motor" joint="right_wheel"/>
  </actuator>

  <sensor>
    <jointvel name="left_wheel_speed" joint="left_wheel"/>
    <jointvel name="right_wheel_speed" joint="right_wheel"/>
    <framepos name="lookahead_pos" objtype="site" objname="lookahead"/>
  </sensor>
</mujoco>
