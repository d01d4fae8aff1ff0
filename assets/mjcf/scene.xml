<!-- lurebot-sim: the biohybrid tank. A circular fish tank (R = 0.25 m) filled with
     water, the LureBot driving on a plate beneath its glass floor, the magnetic lure
     it drags across the floor, and one kinematic (mocap) virtual fish.
     Units: SI (m, kg, s), angles in radians. Every physical number and its source
     is listed in README.md beside this file. -->
<mujoco model="lurebot_tank">
  <compiler angle="radian" autolimits="true"/>

  <!-- 1/300 s is the coarsest step that divides both the 30 Hz control/camera
       period (10 substeps) and the 10 ms firmware tick (3 substeps).
       Water at 25 C: density 997 kg/m^3, dynamic viscosity 8.9e-4 Pa s.
       implicitfast integrates the fluid drag, joint damping and the wheel
       velocity servos implicitly, which keeps the light lure stable. -->
  <option timestep="0.0033333333333333335" integrator="implicitfast" cone="elliptic"
          impratio="10" density="997" viscosity="0.00089" gravity="0 0 -9.81"/>

  <visual>
    <global offwidth="640" offheight="640"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
    <map znear="0.005" zfar="40"/>
  </visual>

  <statistic center="0 0 0" extent="0.6"/>

  <!-- Physical constants of the magnets (no MJCF element carries a magnetic
       moment, so they live here, once; lurebot_sim.physics reads them by name).
       Both moments point up (+z); see README.md for the sizing. -->
  <custom>
    <numeric name="magnet_moment_robot" data="0.375"/>
    <numeric name="magnet_moment_lure" data="0.02"/>
  </custom>

  <default>
    <!-- By default a geom is decoration: drawn, massless, collides with nothing. -->
    <geom contype="0" conaffinity="0" group="2" density="0"/>
    <default class="tank_collision">
      <!-- Collision layer 1: the lure, the tank floor and the wall. MuJoCo's default
           contact softness (0.02 s): stiffer contacts make the light, magnet-loaded
           lure chatter on the floor at this timestep. -->
      <geom contype="1" conaffinity="1" group="3" friction="0.15 0.005 0.0001"/>
    </default>
    <default class="tank_wall">
      <geom type="box" contype="1" conaffinity="1" group="2" friction="0.15 0.005 0.0001"
            rgba="0.82 0.86 0.9 0.6"/>
    </default>
    <default class="robot_collision">
      <!-- Collision layer 2: the robot, its plate and the plate's rim. -->
      <!-- Stiff contacts (time constant 2 timesteps, the stable minimum): a soft
           contact lets the wheel sink and rolls it on a smaller radius. -->
      <geom contype="2" conaffinity="2" group="3" friction="1.0 0.005 0.0001" solref="0.0067 1"/>
    </default>
    <default class="dark_fish">
      <geom type="ellipsoid" rgba="0.13 0.13 0.15 1"/>
    </default>
  </default>

  <include file="tank.xml"/>
  <include file="plate.xml"/>
  <include file="lurebot.xml"/>
  <include file="lure.xml"/>
  <include file="fish.xml"/>
</mujoco>
