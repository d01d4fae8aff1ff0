<!-- The LureBot: a differential-drive robot on a plate beneath the tank's glass
     floor. Planar chassis motion (x, y slides, yaw hinge) plus a vertical slide so
     the wheels carry its weight through contact; pitch and roll are not degrees of
     freedom, so the casters are drawn but carry no load. Wheels are spheres for
     collision (one point contact under the axle: exact rolling kinematics) and are
     driven by velocity servos, as the real steppers turn at the commanded speed
     unless blocked. The magnet sits on the chassis axis, 15 mm above the axle. -->
<mujoco>
  <asset>
    <!-- Emissive, so the LEDs read the same under any lighting, like the real ones. -->
    <material name="led_red" rgba="1 0.1 0.1 1" emission="1"/>
    <material name="led_green" rgba="0.1 1 0.1 1" emission="1"/>
  </asset>
  <worldbody>
    <!-- Body frame: origin on the wheel axle midpoint, +x = forward. -->
    <body name="lurebot" pos="0 0 -0.0305">
      <joint name="robot_x" type="slide" axis="1 0 0" damping="0"/>
      <joint name="robot_y" type="slide" axis="0 1 0" damping="0"/>
      <joint name="robot_z" type="slide" axis="0 0 1" damping="0"/>
      <joint name="robot_yaw" type="hinge" axis="0 0 1" damping="0"/>
      <inertial pos="0 0 0" mass="0.08" diaginertia="1.8e-5 1.8e-5 3.1e-5"/>
      <geom name="chassis" class="robot_collision" type="cylinder" pos="0 0 0.004" size="0.028 0.008"/>
      <geom name="chassis_visual" type="cylinder" pos="0 0 0.004" size="0.028 0.008" rgba="0.25 0.3 0.35 1"/>
      <geom name="caster_front" type="sphere" pos="0.02 0 -0.0065" size="0.0035" rgba="0.6 0.6 0.6 1"/>
      <geom name="caster_back" type="sphere" pos="-0.02 0 -0.0065" size="0.0035" rgba="0.6 0.6 0.6 1"/>
      <geom name="magnet_visual" type="cylinder" pos="0 0 0.015" size="0.005 0.0025" rgba="0.7 0.7 0.75 1"/>
      <site name="robot_magnet" pos="0 0 0.015" size="0.002"/>
      <!-- LEDs for the bottom camera: front red, back green, on the underside. -->
      <geom name="led_front" type="sphere" pos="0.015 0 -0.005" size="0.003" material="led_red"/>
      <geom name="led_back" type="sphere" pos="-0.015 0 -0.005" size="0.003" material="led_green"/>
      <site name="led_front" pos="0.015 0 -0.005" size="0.001"/>
      <site name="led_back" pos="-0.015 0 -0.005" size="0.001"/>

      <body name="left_wheel" pos="0 0.02255 0">
        <joint name="left_wheel" type="hinge" axis="0 1 0" armature="3e-5"/>
        <inertial pos="0 0 0" mass="0.005" diaginertia="1.25e-7 2.5e-7 1.25e-7"/>
        <geom name="left_wheel" class="robot_collision" type="sphere" size="0.010"/>
        <geom name="left_wheel_visual" type="cylinder" euler="1.5707963 0 0" size="0.010 0.002"
              rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="right_wheel" pos="0 -0.02255 0">
        <joint name="right_wheel" type="hinge" axis="0 1 0" armature="3e-5"/>
        <inertial pos="0 0 0" mass="0.005" diaginertia="1.25e-7 2.5e-7 1.25e-7"/>
        <geom name="right_wheel" class="robot_collision" type="sphere" size="0.010"/>
        <geom name="right_wheel_visual" type="cylinder" euler="1.5707963 0 0" size="0.010 0.002"
              rgba="0.1 0.1 0.1 1"/>
      </body>
    </body>
  </worldbody>

  <!-- ctrl = wheel angular speed (rad/s) = rim speed / wheel radius; 100 rad/s is the
       1 m/s cap. forcerange = the stepper's holding torque (estimate). -->
  <actuator>
    <velocity name="left_wheel" joint="left_wheel" kv="0.01" ctrlrange="-100 100" forcerange="-0.05 0.05"/>
    <velocity name="right_wheel" joint="right_wheel" kv="0.01" ctrlrange="-100 100" forcerange="-0.05 0.05"/>
  </actuator>
</mujoco>
