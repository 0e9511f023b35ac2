<!-- TELESAR II stereo robot head (section 4.3, Fig. 24 of Tadakuma et al. 2005): two CCD
     cameras on a two-motor (pan, tilt) head, with a screw that sets the distance between
     the cameras to the operator's eyes. Frame: the slave's shoulder frame (x forward, y left,
     z up [m]); the head stands on the slave's torso, whose top is at z = 0.10 m.
     Values not in the paper are explained in README.md. -->
<mujoco model="telesar_head">
  <compiler angle="degree" autolimits="true"/>

  <default>
    <default class="telesar_head">
      <joint type="hinge" limited="true"/>
      <motor ctrllimited="true" forcelimited="true"/>
      <geom contype="0" conaffinity="0" group="2" rgba="0.3 0.3 0.35 1"/>
      <site group="4" size="0.01"/>
      <!-- 20 W DC motor on a 100:1 gearhead: armature = 100^2 x 1.1e-6 kg m^2 rotor inertia;
           damping [N m s/rad] and frictionloss [N m] are the gearhead's friction. -->
      <default class="head_motor">
        <!-- The motor's torque at the joint is limited to the gearhead's 2.0 N m, gravity
             compensation included (the servo's gravity feed-forward, actuatorgravcomp). -->
        <joint armature="0.011" damping="0.02" frictionloss="0.01" actuatorfrcrange="-2.0 2.0"
               actuatorgravcomp="true"/>
      </default>
      <default class="head_camera">
        <geom type="cylinder" size="0.012 0.015" rgba="0.1 0.1 0.12 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <!-- The neck: fixed on top of the torso, centred on it. -->
    <body name="head_base" childclass="telesar_head" pos="-0.05 0.2 0.10">
      <geom name="head_neck_mount" type="cylinder" size="0.035 0.01" pos="0 0 0.01" mass="0"/>
      <!-- Pan: about z (up); positive turns the head to the left (+y). -->
      <body name="head_pan" pos="0 0 0.02" gravcomp="1">
        <inertial pos="0 0 0.04" mass="0.4" diaginertia="0.0006 0.0006 0.0003"/>
        <joint name="head_pan_joint" class="head_motor" axis="0 0 1" range="-80 80"/>
        <geom name="head_neck" type="cylinder" size="0.025 0.04" pos="0 0 0.04"/>
        <!-- Tilt: about y (left); positive tilts the head down (x towards -z). -->
        <body name="head_tilt" pos="0 0 0.08" gravcomp="1">
          <inertial pos="0.03 0 0.02" mass="0.9" diaginertia="0.0041 0.0030 0.0049"/>
          <joint name="head_tilt_joint" class="head_motor" axis="0 1 0" range="-40 60"/>
          <geom name="head_shell" type="box" size="0.06 0.09 0.05" pos="0.01 0 0.03" rgba="0.82 0.82 0.85 1"/>
          <!-- The two CCD cameras, looking along +x with z up. MuJoCo cameras look along
               their -z with y up: xyaxes = (-y, +z) of the head. The lenses' front
               faces are the optical centres. The session moves cameras and lenses to
               y = +-baseline/2 (the screw); 64 mm here. -->
          <geom name="head_lens_left" class="head_camera" pos="0.07 0.032 0.05" quat="0.7071068 0 0.7071068 0"/>
          <geom name="head_lens_right" class="head_camera" pos="0.07 -0.032 0.05" quat="0.7071068 0 0.7071068 0"/>
          <camera name="eye_left" pos="0.086 0.032 0.05" xyaxes="0 -1 0 0 0 1" fovy="45"/>
          <camera name="eye_right" pos="0.086 -0.032 0.05" xyaxes="0 -1 0 0 0 1" fovy="45"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Position servos with a speed-limited set-point, inside MuJoCo (so every engine that
         steps the world runs them): ctrl = the set-point's rate [rad/s], limited to the
         4.0 rad/s speed limit; act = the set-point [rad], kept in the usable range (the
         joint range less 3 deg at each end, in radians: -77/77 and -37/57 deg); torque =
         600 N m/rad x (act - q) - 6 N m s/rad x qd, at most the gearhead's 2.0 N m. -->
    <intvelocity name="head_pan" joint="head_pan_joint" class="telesar_head" kp="600" kv="6"
                 ctrlrange="-4.0 4.0" actrange="-1.3439035 1.3439035" forcerange="-2.0 2.0"/>
    <intvelocity name="head_tilt" joint="head_tilt_joint" class="telesar_head" kp="600" kv="6"
                 ctrlrange="-4.0 4.0" actrange="-0.6457718 0.9948377" forcerange="-2.0 2.0"/>
  </actuator>

  <keyframe>
    <!-- Not "home": a scene that includes this file next to the arm keeps the arm's "home"
         (MuJoCo fills the head's qpos of that key with 0, the same pose). -->
    <key name="head_home" qpos="0 0"/>
  </keyframe>
</mujoco>
