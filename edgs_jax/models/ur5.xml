<!--
  Universal Robots UR5 (CB3, "series 3"), written for edgs-jax.

  Frames. The model origin is the controller's `base` frame (z up), which
  is DH frame 0. Each link body's frame is the standard-DH frame of the
  previous joint turned by its joint angle, so every joint turns about its
  body's z axis at the body origin, and the body offsets are the DH
  parameters themselves: body i+1 sits at (a_i, 0, d_i) turned Rx(alpha_i)
  in body i. The site `flange` is DH frame 6, i.e. `tool0` (z out of the
  flange, the pose the controller reports with a zero TCP); its pose equals
  standard-DH forward kinematics

      T06 = prod_i Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)

  with d1 = 0.089159, a2 = -0.425, a3 = -0.39225, d4 = 0.10915,
  d5 = 0.09465, d6 = 0.0823, alpha = (pi/2, 0, 0, pi/2, -pi/2, 0).
  At q = 0 the arm points along -x and the flange sits at
  (-0.81725, -0.19145, -0.00549).

  Limits: +-2 pi on every joint, the elbow +-pi (the shoulder blocks more).
  Masses (kg): base 4.0, shoulder 3.7, upper arm 8.393, forearm 2.33,
  wrist 1 1.219, wrist 2 1.219, wrist 3 0.1879; inertias are solid
  cylinders around each link. Link centre lines: the upper arm runs
  0.13585 m out along the shoulder-lift axis, the forearm 0.0162 m
  (0.13585 - 0.1197), so the wrist-1 offset adds up to d4.

  Actuators: position servos on the six joints, ctrlrange = joint range;
  kp 2000 / kv 400 and a 150 N m force limit for the three large joints,
  kp 500 / kv 100 and 28 N m for the wrists. gravcomp = 1 on every link:
  the controller compensates gravity itself.

  Collision: capsules, contype 2 / conaffinity 1 (the arm collides with the
  table and objects, not with itself or the hand).
-->
<mujoco model="ur5">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <default class="ur5">
      <joint type="hinge" axis="0 0 1" range="-6.283185307179586 6.283185307179586" armature="0.1"/>
      <geom type="capsule" contype="2" conaffinity="1" condim="3" friction="0.6 0.005 0.0001" rgba="0.6 0.65 0.7 1"/>
      <site size="0.004" rgba="0.1 0.8 0.2 1" group="4"/>
      <position kp="2000" kv="400" forcerange="-150 150" ctrlrange="-6.283185307179586 6.283185307179586"/>
      <default class="ur5_wrist">
        <position kp="500" kv="100" forcerange="-28 28"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="ur5">
      <inertial pos="0 0 0.043" mass="4.0" diaginertia="0.00809 0.00809 0.01125"/>
      <geom name="base" type="cylinder" pos="0 0 0.043" size="0.075 0.043" rgba="0.25 0.27 0.3 1"/>

      <body name="shoulder_link" gravcomp="1">
        <joint name="shoulder_pan_joint"/>
        <inertial pos="0 -0.02 0.089159" mass="3.7" diaginertia="0.010267 0.010267 0.00666"/>
        <geom name="shoulder" fromto="0 0 0.065 0 0 0.089159" size="0.06"/>
        <geom name="shoulder_lift_housing" fromto="0 0 0.089159 0 -0.07 0.089159" size="0.06"/>

        <body name="upper_arm_link" pos="0 0 0.089159" quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
          <joint name="shoulder_lift_joint"/>
          <inertial pos="-0.2125 0 0.13585" mass="8.393" diaginertia="0.015107 0.133859 0.133859"/>
          <geom name="upper_arm_housing" fromto="0 0 0.075 0 0 0.19" size="0.06"/>
          <geom name="upper_arm" fromto="-0.05 0 0.13585 -0.375 0 0.13585" size="0.05"/>
          <geom name="elbow_housing" fromto="-0.425 0 0.09 -0.425 0 0.18" size="0.055"/>

          <body name="forearm_link" pos="-0.425 0 0" gravcomp="1">
            <joint name="elbow_joint" range="-3.141592653589793 3.141592653589793"/>
            <inertial pos="-0.196125 0 0.0162" mass="2.33" diaginertia="0.004194 0.031970 0.031970"/>
            <geom name="forearm_elbow" fromto="0 0 -0.01 0 0 0.08" size="0.05"/>
            <geom name="forearm" fromto="-0.04 0 0.0162 -0.36 0 0.0162" size="0.038"/>

            <body name="wrist_1_link" pos="-0.39225 0 0" gravcomp="1">
              <joint name="wrist_1_joint"/>
              <inertial pos="0 0 0.09" mass="1.219" diaginertia="0.002557 0.002557 0.002194"/>
              <geom name="wrist_1" fromto="0 0 -0.015 0 0 0.07" size="0.045"/>
              <geom name="wrist_2_housing" fromto="0 0.03 0.10915 0 -0.045 0.10915" size="0.045"/>

              <body name="wrist_2_link" pos="0 0 0.10915" quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
                <joint name="wrist_2_joint"/>
                <inertial pos="0 0 0.09" mass="1.219" diaginertia="0.002557 0.002557 0.002194"/>
                <geom name="wrist_2" fromto="0 0 0.04 0 0 0.06" size="0.045"/>
                <geom name="wrist_3_housing" fromto="0 -0.03 0.09465 0 0.04 0.09465" size="0.045"/>

                <body name="wrist_3_link" pos="0 0 0.09465" quat="0.7071067811865476 -0.7071067811865476 0 0" gravcomp="1">
                  <joint name="wrist_3_joint"/>
                  <inertial pos="0 0 0.065" mass="0.1879" diaginertia="0.0000847 0.0000847 0.000132"/>
                  <geom name="flange" fromto="0 0 0.035 0 0 0.0448" size="0.0375" rgba="0.25 0.27 0.3 1"/>
                  <site name="flange" pos="0 0 0.0823"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="shoulder_pan" class="ur5" joint="shoulder_pan_joint"/>
    <position name="shoulder_lift" class="ur5" joint="shoulder_lift_joint"/>
    <position name="elbow" class="ur5" joint="elbow_joint" ctrlrange="-3.141592653589793 3.141592653589793"/>
    <position name="wrist_1" class="ur5_wrist" joint="wrist_1_joint"/>
    <position name="wrist_2" class="ur5_wrist" joint="wrist_2_joint"/>
    <position name="wrist_3" class="ur5_wrist" joint="wrist_3_joint"/>
  </actuator>
</mujoco>
