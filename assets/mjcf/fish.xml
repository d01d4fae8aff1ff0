<!-- The virtual fish: kinematic (mocap), posed every control step by a fish model
     (lurebot_sim.agents.FishDriver). A 3.5 cm fish drawn as a chain that bends:
     the head and trunk (body "fish", the fish's pose) and three tail segments, each
     its own mocap body hinged at the site "fish_joint_K" of the segment before it;
     lurebot_sim.physics.fish_body poses the chain from the fish's kick phase (the tail
     beats after each kick and trails the turn the kick made). Every geom is decoration
     (the scene's default class: no contact, no mass): the chain changes no dynamics.
     The fish's pose is the straight silhouette's area centroid (seen from above).
     Parked at (-0.12, 0) heading +y, straight, until a driver moves it. Colours: the
     fish's contrast to the floor measured on real footage (README.md). -->
<mujoco>
  <default>
    <default class="fish_skin">
      <geom type="ellipsoid" rgba="0.3 0.3 0.32 1"/>
    </default>
  </default>
  <worldbody>
    <body name="fish" mocap="true" pos="-0.12 0 0.0045" quat="0.70710678 0 0 0.70710678">
      <geom name="fish_body_visual" class="fish_skin" pos="0.0063 0 0" size="0.009 0.0033 0.0015"/>
      <site name="fish_centre" pos="0 0 0" size="0.001"/>
      <site name="fish_joint_a" pos="0.0013 0 0" size="0.0005"/>
    </body>
    <body name="fish_tail_a" mocap="true" pos="-0.12 0.0013 0.0045" quat="0.70710678 0 0 0.70710678">
      <geom name="fish_tail_a_visual" class="fish_skin" pos="-0.004 0 0" size="0.0058 0.0026 0.0012"/>
      <site name="fish_joint_b" pos="-0.009 0 0" size="0.0005"/>
    </body>
    <body name="fish_tail_b" mocap="true" pos="-0.12 -0.0077 0.0045" quat="0.70710678 0 0 0.70710678">
      <geom name="fish_tail_b_visual" class="fish_skin" pos="-0.0033 0 0" size="0.0045 0.0015 0.0008"/>
      <site name="fish_joint_c" pos="-0.007 0 0" size="0.0005"/>
    </body>
    <body name="fish_fin" mocap="true" pos="-0.12 -0.0147 0.0045" quat="0.70710678 0 0 0.70710678">
      <geom name="fish_fin_visual" class="fish_skin" pos="-0.0022 0 0" size="0.003 0.0017 0.0005"
            rgba="0.42 0.42 0.44 1"/>
      <site name="fish_tip" pos="-0.005 0 0" size="0.0005"/>
    </body>
  </worldbody>
</mujoco>
