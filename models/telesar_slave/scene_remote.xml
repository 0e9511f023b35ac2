<!-- Remote site: the TELESAR II slave arm with its environment. The slave's shoulder is the
     world origin (x forward, y left, z up) [m]; the floor is 1.3 m below it. -->
<mujoco model="telesar_remote_site">
  <include file="telesar_slave.xml"/>
  <!-- The stereo head on the torso (after the arm: the arm's joints keep qpos 0..6). -->
  <include file="../telesar_head/telesar_head.xml"/>

  <option timestep="0.001" integrator="implicitfast" cone="elliptic"/>

  <statistic center="0.25 0 -0.3" extent="1.2"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="150" elevation="-20"/>
  </visual>

  <default>
    <default class="environment">
      <geom contype="1" conaffinity="1" condim="3" group="1"/>
    </default>
  </default>

  <asset>
    <texture type="2d" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300"/>
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="5 5"/>
  </asset>

  <custom>
    <!-- The removable forearm weight of experiment 3: mass [kg] and the (massless) body that carries it. -->
    <numeric name="forearm_weight_mass" data="0.5"/>
    <text name="forearm_weight_body" data="forearm_weight"/>
  </custom>

  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" pos="0 0 -1.3" material="groundplane" class="environment"/>
    <geom name="torso" type="box" size="0.12 0.16 0.3" pos="-0.05 0.2 -0.2" contype="0" conaffinity="0"
          rgba="0.5 0.5 0.55 1"/>

    <!-- Table: top surface at z = -0.55 m. -->
    <body name="table" pos="0.55 0 -0.575">
      <geom name="table_top" type="box" size="0.25 0.45 0.025" class="environment" rgba="0.55 0.4 0.25 1"/>
      <geom name="table_leg" type="cylinder" size="0.04 0.36" pos="0 0 -0.385" class="environment" rgba="0.4 0.3 0.2 1"/>
    </body>

    <!-- Wall: a mocap body, so the session can move it. Its face (normal -x, towards the
         robot) sits 10 mm in front of the body origin: face x = body x - 0.01 m. A soft
         contact (10 ms time constant) stands in for a padded panel. -->
    <body name="wall" mocap="true" pos="0.50 -0.05 -0.3">
      <geom name="wall" type="box" size="0.01 0.35 0.35" class="environment" solref="0.01 1"
            solimp="0.95 0.99 0.001" rgba="0.7 0.75 0.8 0.6"/>
    </body>

    <!-- Handshake partner: a hand on three sprung slides (200 N/m, 12 N s/m) hung from a
         mocap base. Moving the base far away removes it. -->
    <body name="partner_base" mocap="true" pos="0.40 -0.30 -0.30">
      <geom name="partner_arm" type="capsule" size="0.03" fromto="0.25 0 -0.05 0.08 0 0" contype="0"
            conaffinity="0" rgba="0.85 0.7 0.55 1"/>
      <body name="partner_hand">
        <inertial pos="0 0 0" mass="0.4" diaginertia="0.0008 0.0008 0.0004"/>
        <joint name="partner_x" type="slide" axis="1 0 0" range="-0.1 0.1" stiffness="200" damping="12"/>
        <joint name="partner_y" type="slide" axis="0 1 0" range="-0.1 0.1" stiffness="200" damping="12"/>
        <joint name="partner_z" type="slide" axis="0 0 1" range="-0.1 0.1" stiffness="200" damping="12"/>
        <geom name="partner_hand" type="capsule" size="0.035" fromto="0.05 0 0 -0.03 0 0" class="environment"
              solref="0.01 1" rgba="0.9 0.72 0.58 1"/>
      </body>
    </body>
  </worldbody>

</mujoco>
