<!--
  ikbench 4-DOF arm (report Table A2.1): the single source of the arm's physical
  parameters. The analytic model in ikbench/arm.py reads every length, mass,
  inertia and limit from this file once MuJoCo has compiled it.

  World frame: origin at the shoulder (joint between L1 and L2), z up.
  Joint 1 turns the arm about the vertical axis; joints 2-4 are parallel
  horizontal hinges, positive lifts the link (axis -y of the link frame).
  Links: uniform thin rods, radius 0.01 m, 1.0 kg each; MuJoCo computes each
  cylinder's inertia from its size and mass (m r^2/2 axial, m L^2/12 + m r^2/4
  transverse).
  No contacts, damping, friction or armature: inverse dynamics is pure
  rigid-body torque.
-->
<mujoco model="arm4dof">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="RK4">
    <flag contact="disable"/>
  </option>

  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.95 0.97 1.0" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1="0.82 0.84 0.86" rgb2="0.7 0.72 0.75"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>

  <default>
    <joint type="hinge" limited="true" damping="0" frictionloss="0" armature="0"/>
    <geom type="cylinder" size="0.01" mass="1.0" contype="0" conaffinity="0" rgba="0.2 0.35 0.75 1"/>
    <site size="0.02" rgba="0.9 0.3 0.2 1"/>
    <!-- Visual only: capsules thick enough to see in a rendering; no mass, no contact, so the
         dynamics are the rods' alone (tests: mj_inverse unchanged to 1e-12 without them). -->
    <default class="visual">
      <geom type="capsule" size="0.07" mass="0" contype="0" conaffinity="0" group="1" rgba="0.08 0.15 0.5 1"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 -4 6" dir="0 0.5 -1"/>
    <geom name="floor" type="plane" size="4 4 0.05" pos="0 0 -1.0" mass="0" material="grid" rgba="1 1 1 1"/>
    <site name="foot" pos="0 0 -1.0"/>
    <body name="link1" pos="0 0 0">
      <joint name="joint1" axis="0 0 1" range="-180 180"/>
      <geom name="link1" fromto="0 0 -1.0 0 0 0"/>
      <geom name="link1_visual" class="visual" fromto="0 0 -1.0 0 0 0"/>
      <site name="shoulder" pos="0 0 0"/>
      <body name="link2" pos="0 0 0">
        <joint name="joint2" axis="0 -1 0" range="-90 90"/>
        <geom name="link2" fromto="0 0 0 1.0 0 0"/>
        <geom name="link2_visual" class="visual" fromto="0 0 0 1.0 0 0"/>
        <body name="link3" pos="1.0 0 0">
          <joint name="joint3" axis="0 -1 0" range="-90 90"/>
          <geom name="link3" fromto="0 0 0 1.0 0 0"/>
          <geom name="link3_visual" class="visual" fromto="0 0 0 1.0 0 0"/>
          <site name="elbow" pos="0 0 0"/>
          <body name="link4" pos="1.0 0 0">
            <joint name="joint4" axis="0 -1 0" range="-90 90"/>
            <geom name="link4" fromto="0 0 0 1.0 0 0"/>
            <geom name="link4_visual" class="visual" fromto="0 0 0 1.0 0 0"/>
            <site name="wrist" pos="0 0 0"/>
            <site name="effector" pos="1.0 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="joint1" joint="joint1" ctrllimited="false"/>
    <motor name="joint2" joint="joint2" ctrllimited="false"/>
    <motor name="joint3" joint="joint3" ctrllimited="false"/>
    <motor name="joint4" joint="joint4" ctrllimited="false"/>
  </actuator>
</mujoco>
