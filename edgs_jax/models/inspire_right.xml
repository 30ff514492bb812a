<!--
  Inspire RH56 right hand (RH56DFX / RH56DFTP kinematics), written for edgs-jax.

  Frames. The root body `hand` is the wrist mount (the arm flange), fixed at
  the origin: +z along the extended fingers, +x the palm normal (the palm
  faces +x and the fingers curl toward +x), +y toward the index finger and
  the thumb. Every link frame has its origin on its joint axis, +y the joint
  axis (positive angle = closing), +z along the link toward the next joint
  (or the fingertip), +x toward the palmar side. Capsules run along link z.

  Kinematics. Joint positions, axes and limits are the public dex-urdf
  right-hand figures (joint origins, axes, limits, fingertip frames),
  re-expressed in the frames above; link frames were slid along their joint
  axes onto the finger centre line, which leaves the kinematics unchanged.
  At all joints zero the fingertip ends (tip frame of the URDF, on link z at
  the link length) match the URDF's forward kinematics to < 0.01 mm.

  Coupling (equality `joint` constraints, polycoef a0 a1): dex-urdf's
    finger intermediate = 1.06399 * proximal - 0.04545
    thumb intermediate  = 1.334 * thumb pitch,  thumb distal = 0.667 * thumb pitch
  The thumb intermediate / distal upper limits are the image of the pitch
  range under the coupling (0.8004, 0.4002), so limit and coupling agree.

  Actuators: six position servos in the order of the action's h (little,
  ring, middle, index, thumb_bend, thumb_rotation); ctrlrange = the driver
  joint's range, so ctrl = lo + h * (hi - lo), h in [0, 1], 0 open.
  Force limits follow the measured fingertip forces (about 7 N for the
  fingers, 13 N for the thumb bend) through the coupled lever arms.

  Mass 0.540 kg, the figure commonly quoted for the commercial hand (not
  confirmed by a spec sheet): finger and thumb links keep the URDF's link
  masses (0.050 kg together); the palm, which holds the six linear actuators,
  takes the rest (0.490 kg; the URDF's CAD-shell palm has 0.141 kg).
  Inertias follow from the collision geoms. gravcomp = 1 on every body
  (the hand's servos hold its own weight).

  Collision: boxes for the palm, capsules for the links; contype 2 /
  conaffinity 1, so the hand collides with objects and the table (contype 1)
  but not with itself or the arm. condim 4 (torsional friction) everywhere;
  the distal links carry the rubber fingertip pads (friction 1.0). A scene
  that wants its objects' own friction to govern should give them priority 1.

  Sites: `palm` (centre of the palmar face of the palm, frame = hand frame)
  and the fingertip pads `little_tip` ... `thumb_tip`: on the palmar surface
  of the distal capsule, one radius short of its end, frame = the distal
  link frame (+x the outward pad normal).
-->
<mujoco model="inspire_right">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <default>
    <default class="inspire">
      <joint type="hinge" axis="0 1 0" damping="0.1" armature="0.001"/>
      <geom contype="2" conaffinity="1" condim="4" friction="0.6 0.02 0.0001"
            solref="0.01 1" solimp="0.95 0.99 0.001" rgba="0.75 0.75 0.78 1"/>
      <site size="0.002" rgba="1 0.3 0.1 1" group="4"/>
      <equality solref="0.005 1"/>
      <position kp="5" forcerange="-0.8 0.8"/>
      <default class="inspire_palm">
        <geom type="box" rgba="0.25 0.25 0.28 1"/>
      </default>
      <default class="inspire_link">
        <geom type="capsule"/>
      </default>
      <default class="inspire_pad">
        <geom type="capsule" friction="1.0 0.02 0.0001" rgba="0.15 0.15 0.15 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="hand" childclass="inspire" gravcomp="1">
      <geom name="wrist" class="inspire_palm" pos="0 0 0.0139" size="0.028 0.028 0.0139" mass="0.10"/>
      <geom name="palm_base" class="inspire_palm" pos="0.0032 0 0.038" size="0.01955 0.0287 0.0101" mass="0.06"/>
      <geom name="palm" class="inspire_palm" pos="0.0032 0 0.0682" size="0.01955 0.0407 0.02" mass="0.17"/>
      <geom name="palm_distal" class="inspire_palm" pos="0 0 0.1081" size="0.0161 0.0407 0.02" mass="0.14"/>
      <geom name="knuckle_little" class="inspire_palm" pos="0.0016 -0.0309 0.134" size="0.00625 0.00445 0.00555" mass="0.005"/>
      <geom name="knuckle_ring" class="inspire_palm" pos="0.0016 -0.0118 0.134" size="0.00625 0.00445 0.00555" mass="0.005"/>
      <geom name="knuckle_middle" class="inspire_palm" pos="0.0016 0.0070 0.134" size="0.00625 0.00445 0.00555" mass="0.005"/>
      <geom name="knuckle_index" class="inspire_palm" pos="0.0016 0.0262 0.134" size="0.00625 0.00445 0.00555" mass="0.005"/>
      <site name="palm" pos="0.02275 0 0.0682"/>

      <body name="little_proximal" pos="-0.000285 -0.031455 0.135083" quat="0.997919 0.052285 0.037677 0.001974" gravcomp="1">
        <joint name="little_proximal_joint" range="0 1.47"/>
        <geom name="little_proximal" class="inspire_link" fromto="0 0 0 0 0 0.032132" size="0.008" mass="0.00424"/>
        <body name="little_intermediate" pos="0 0 0.032132" quat="0.999637 0 -0.026925 0" gravcomp="1">
          <joint name="little_intermediate_joint" range="-0.04545 1.56"/>
          <geom name="little_intermediate" class="inspire_pad" fromto="0 0 0 0 0 0.031509" size="0.0055" mass="0.00360"/>
          <site name="little_tip" pos="0.0055 0 0.031509"/>
        </body>
      </body>

      <body name="ring_proximal" pos="-0.000285 -0.012279 0.136596" quat="0.998945 0.026175 0.037716 0.000988" gravcomp="1">
        <joint name="ring_proximal_joint" range="0 1.47"/>
        <geom name="ring_proximal" class="inspire_link" fromto="0 0 0 0 0 0.032132" size="0.008" mass="0.00424"/>
        <body name="ring_intermediate" pos="0 0 0.032132" quat="0.999584 0 -0.028846 0" gravcomp="1">
          <joint name="ring_intermediate_joint" range="-0.04545 1.56"/>
          <geom name="ring_intermediate" class="inspire_pad" fromto="0 0 0 0 0 0.039007" size="0.006" mass="0.00457"/>
          <site name="ring_tip" pos="0.006 0 0.039007"/>
        </body>
      </body>

      <body name="middle_proximal" pos="-0.000285 0.00695 0.1371" quat="0.999288 0 0.037729 0" gravcomp="1">
        <joint name="middle_proximal_joint" range="0 1.47"/>
        <geom name="middle_proximal" class="inspire_link" fromto="0 0 0 0 0 0.032132" size="0.008" mass="0.00424"/>
        <body name="middle_intermediate" pos="0 0 0.032132" quat="0.999627 0 -0.027319 0" gravcomp="1">
          <joint name="middle_intermediate_joint" range="-0.04545 1.56"/>
          <geom name="middle_intermediate" class="inspire_pad" fromto="0 0 0 0 0 0.04201" size="0.006" mass="0.00504"/>
          <site name="middle_tip" pos="0.006 0 0.04201"/>
        </body>
      </body>

      <body name="index_proximal" pos="-0.000285 0.026272 0.136739" quat="0.999019 -0.017431 0.0407 -0.00071" gravcomp="1">
        <joint name="index_proximal_joint" range="0 1.47"/>
        <geom name="index_proximal" class="inspire_link" fromto="0 0 0 0 0 0.032132" size="0.008" mass="0.00424"/>
        <body name="index_intermediate" pos="0 0 0.032132" quat="0.999493 0 -0.031824 0" gravcomp="1">
          <joint name="index_intermediate_joint" range="-0.04545 1.56"/>
          <geom name="index_intermediate" class="inspire_pad" fromto="0 0 0 0 0 0.039007" size="0.006" mass="0.00457"/>
          <site name="index_tip" pos="0.006 0 0.039007"/>
        </body>
      </body>

      <body name="thumb_base" pos="0.01696 0.02045 0.0691" quat="0.638139 -0.638137 0.304597 -0.304599" gravcomp="1">
        <joint name="thumb_yaw_joint" range="0 1.308"/>
        <geom name="thumb_base" class="inspire_link" fromto="0 0 0 0 0 0.0095" size="0.007" mass="0.00189"/>
        <body name="thumb_proximal" pos="-0.006567 0.00925 0.00944" quat="0.706819 0.420217 0.020201 -0.568697" gravcomp="1">
          <joint name="thumb_pitch_joint" range="0 0.6"/>
          <geom name="thumb_proximal" class="inspire_link" fromto="0 0 0 0 0 0.056001" size="0.009" mass="0.00661"/>
          <body name="thumb_intermediate" pos="0 0 0.056001" quat="0.995003 0 -0.099847 0" gravcomp="1">
            <joint name="thumb_intermediate_joint" range="0 0.8004"/>
            <geom name="thumb_intermediate" class="inspire_link" fromto="0 0 0 0 0 0.022652" size="0.008" mass="0.00378"/>
            <body name="thumb_distal" pos="0 0 0.022652" quat="0.997511 0 0.070516 0" gravcomp="1">
              <joint name="thumb_distal_joint" range="0 0.4002"/>
              <geom name="thumb_distal" class="inspire_pad" fromto="0 0 0 0 0 0.017577" size="0.007" mass="0.00334"/>
              <site name="thumb_tip" pos="0.007 0 0.017577"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <joint name="little_coupling" class="inspire" joint1="little_intermediate_joint" joint2="little_proximal_joint" polycoef="-0.04545 1.06399 0 0 0"/>
    <joint name="ring_coupling" class="inspire" joint1="ring_intermediate_joint" joint2="ring_proximal_joint" polycoef="-0.04545 1.06399 0 0 0"/>
    <joint name="middle_coupling" class="inspire" joint1="middle_intermediate_joint" joint2="middle_proximal_joint" polycoef="-0.04545 1.06399 0 0 0"/>
    <joint name="index_coupling" class="inspire" joint1="index_intermediate_joint" joint2="index_proximal_joint" polycoef="-0.04545 1.06399 0 0 0"/>
    <joint name="thumb_intermediate_coupling" class="inspire" joint1="thumb_intermediate_joint" joint2="thumb_pitch_joint" polycoef="0 1.334 0 0 0"/>
    <joint name="thumb_distal_coupling" class="inspire" joint1="thumb_distal_joint" joint2="thumb_pitch_joint" polycoef="0 0.667 0 0 0"/>
  </equality>

  <actuator>
    <position name="little" class="inspire" joint="little_proximal_joint" ctrlrange="0 1.47"/>
    <position name="ring" class="inspire" joint="ring_proximal_joint" ctrlrange="0 1.47"/>
    <position name="middle" class="inspire" joint="middle_proximal_joint" ctrlrange="0 1.47"/>
    <position name="index" class="inspire" joint="index_proximal_joint" ctrlrange="0 1.47"/>
    <position name="thumb_bend" class="inspire" joint="thumb_pitch_joint" ctrlrange="0 0.6" kp="10" forcerange="-2 2"/>
    <position name="thumb_rotation" class="inspire" joint="thumb_yaw_joint" ctrlrange="0 1.308" forcerange="-1 1"/>
  </actuator>
</mujoco>
