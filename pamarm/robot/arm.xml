<!--
  Four-DoF Igus Robolink arm of the paper (fig:arm, fig:system b).
  Geometry and masses after the group's public "pamy1" MuJoCo model (docs/calibration.md):
  DoF1 about the vertical axis; DoF2 about a horizontal axis 0.075 m above it; DoF3 about a
  parallel axis 0.405 m along the upper arm; DoF4 about the forearm's long axis; tool point
  0.19 m beyond DoF3 plus a light 0.1 m end effector. Joint housings 0.03 kg each, upper-arm
  tube (r 13 mm, 0.29 m) 0.148 kg, forearm tube (0.15 m) 0.114 kg, handle 0.02 kg, end
  effector 0.07 kg (a light paddle). Joint ranges +-85 deg (the mechanical stops: limits made
  stiff and engaged ahead of contact from configuration, docs/calibration.md).
  Muscles are not MuJoCo actuators: their torques come from pamarm.robot.sim between
  mj_step1 and mj_step2. Damping, armature and friction are set from configuration.
-->
<mujoco model="pamarm">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <!-- Dry friction (frictionloss, set per step from the cable tensions) made nearly hard: a
         stiff, almost fully impeding constraint so that a torque below the friction holds the
         joint instead of letting it creep, as MuJoCo's default soft friction would. -->
    <joint type="hinge" range="-85 85" limited="true" solreffriction="0.002 1"
           solimpfriction="0.99 0.999 0.001"/>
    <geom contype="0" conaffinity="0" rgba="0.75 0.75 0.78 1"/>
  </default>
  <worldbody>
    <light pos="0.5 -1 1.5" dir="-0.3 0.6 -1"/>
    <geom name="floor" type="plane" size="1 1 0.01" pos="0 0 -0.3" rgba="0.9 0.9 0.9 1"/>
    <geom name="base" type="cylinder" size="0.05 0.15" pos="0 0 -0.15" rgba="0.3 0.3 0.3 1"/>
    <body name="link1">
      <joint name="dof1" axis="0 0 1"/>
      <geom name="housing1" type="sphere" size="0.03" pos="0 0 0.0375" mass="0.03"/>
      <body name="link2" pos="0 0 0.075">
        <joint name="dof2" axis="0 1 0"/>
        <geom name="housing2" type="sphere" size="0.03" mass="0.03"/>
        <geom name="upper_arm" type="cylinder" size="0.013 0.145" pos="0 0 0.2025" mass="0.148"/>
        <geom name="housing3" type="sphere" size="0.03" pos="0 0 0.39" mass="0.03"/>
        <body name="link3" pos="0 0 0.405">
          <joint name="dof3" axis="0 1 0"/>
          <geom name="housing4" type="sphere" size="0.03" pos="0 0 0.015" mass="0.03"/>
          <body name="link4" pos="0 0 0.03">
            <joint name="dof4" axis="0 0 1"/>
            <geom name="housing5" type="sphere" size="0.025" mass="0.03"/>
            <geom name="forearm" type="cylinder" size="0.013 0.075" pos="0 0 0.085" mass="0.114"/>
            <geom name="handle" type="cylinder" size="0.015 0.01" pos="0 0 0.17" mass="0.02"/>
            <geom name="end_effector" type="box" size="0.075 0.004 0.05" pos="0 0 0.24" mass="0.07"
                  rgba="0.8 0.2 0.2 1"/>
            <site name="tool" pos="0 0 0.26" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
