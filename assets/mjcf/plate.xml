<!-- The plate the LureBots drive on, beneath the tank's glass floor (one for every robot of
     the scene): hidden, so the bottom camera sees the robots' LEDs through it, with a rim
     that keeps the robots under the tank. -->
<mujoco>
  <worldbody>
    <body name="robot_plate" pos="0 0 -0.0405">
      <geom name="plate" class="robot_collision" type="plane" size="0.4 0.4 0.01"/>
      <geom name="rim_east" class="robot_collision" type="box" pos="0.33 0 0.01" size="0.01 0.34 0.01"/>
      <geom name="rim_west" class="robot_collision" type="box" pos="-0.33 0 0.01" size="0.01 0.34 0.01"/>
      <geom name="rim_north" class="robot_collision" type="box" pos="0 0.33 0.01" size="0.34 0.01 0.01"/>
      <geom name="rim_south" class="robot_collision" type="box" pos="0 -0.33 0.01" size="0.34 0.01 0.01"/>
    </body>

  </worldbody>
</mujoco>
