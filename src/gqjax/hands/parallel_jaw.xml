<!-- gqjax built-in hand: a parallel-jaw gripper (written for this project).

     Hand frame: the body "base".  The palm faces +z (site "palm": its z axis
     is the approach direction).  Two fingers slide towards each other along
     y; qpos 0 is fully open (98 mm between the pads), 0.048 m per finger
     closes them to 2 mm.  The sites "left_pad" / "right_pad" sit at the
     centres of the inner pad faces (contact radius 0).  Two point contacts
     cannot resist torque about the line joining them, so pair this hand with
     a soft-finger GraspModel (soft_finger=gamma) for force closure.
-->
<mujoco model="gqjax_parallel_jaw">
  <compiler angle="radian" autolimits="true"/>
  <option gravity="0 0 0"/>

  <custom>
    <text name="gqjax_fingertips" data="left_pad right_pad"/>
    <numeric name="gqjax_tip_radius" data="0 0"/>
    <text name="gqjax_palm" data="palm"/>
  </custom>

  <default>
    <joint type="slide" damping="0.05" range="0 0.048"/>
    <geom contype="1" conaffinity="1" condim="3" friction="1 0.005 0.0001" rgba="0.55 0.57 0.62 1"/>
    <site size="0.003" rgba="0.9 0.2 0.2 1"/>
  </default>

  <worldbody>
    <body name="base">
      <geom name="palm" type="box" pos="0 0 -0.015" size="0.02 0.065 0.015"/>
      <site name="palm" pos="0 0 0"/>

      <body name="left" pos="0 0.055 0">
        <joint name="left" axis="0 -1 0"/>
        <geom name="left_finger" type="box" pos="0 0 0.03" size="0.01 0.006 0.03"/>
        <site name="left_pad" pos="0 -0.006 0.045"/>
      </body>

      <body name="right" pos="0 -0.055 0">
        <joint name="right" axis="0 1 0"/>
        <geom name="right_finger" type="box" pos="0 0 0.03" size="0.01 0.006 0.03"/>
        <site name="right_pad" pos="0 0.006 0.045"/>
      </body>
    </body>
  </worldbody>

  <keyframe>
    <key name="open" qpos="0 0"/>
  </keyframe>
</mujoco>
