<!-- gqjax built-in hand: a three-finger gripper (written for this project).

     Hand frame: the body "base".  The palm faces +z (site "palm": its z axis
     is the approach direction).  Three fingers sit 120 degrees apart on a
     circle of radius 30 mm; each has a proximal and a distal hinge that curl
     it towards the palm axis (positive angles close the hand).  Fingertips
     are spheres of radius 9 mm; the sites "f*_tip" sit at their centres, so
     a fingertip touches the object when its site is 9 mm from the surface
     (declared to gqjax in the custom fields below).
-->
<mujoco model="gqjax_three_finger">
  <compiler angle="radian" autolimits="true"/>
  <option gravity="0 0 0"/>

  <custom>
    <text name="gqjax_fingertips" data="f0_tip f1_tip f2_tip"/>
    <numeric name="gqjax_tip_radius" data="0.009 0.009 0.009"/>
    <text name="gqjax_palm" data="palm"/>
  </custom>

  <default>
    <joint type="hinge" axis="0 -1 0" damping="0.05"/>
    <geom contype="1" conaffinity="1" condim="3" friction="1 0.005 0.0001" rgba="0.55 0.57 0.62 1"/>
    <site size="0.003" rgba="0.9 0.2 0.2 1"/>
    <default class="proximal">
      <joint range="-0.7 1.5"/>
    </default>
    <default class="distal">
      <joint range="0 1.6"/>
    </default>
  </default>

  <worldbody>
    <body name="base">
      <geom name="palm" type="cylinder" pos="0 0 -0.012" size="0.045 0.012"/>
      <site name="palm" pos="0 0 0"/>

      <body name="f0_base" pos="0.03 0 0" euler="0 0 0">
        <joint name="f0_proximal" class="proximal"/>
        <geom name="f0_proximal" type="capsule" fromto="0 0 0 0 0 0.05" size="0.009"/>
        <body name="f0_distal" pos="0 0 0.05">
          <joint name="f0_distal" class="distal"/>
          <geom name="f0_distal" type="capsule" fromto="0 0 0 0 0 0.035" size="0.008"/>
          <geom name="f0_tip" type="sphere" pos="0 0 0.035" size="0.009"/>
          <site name="f0_tip" pos="0 0 0.035"/>
        </body>
      </body>

      <body name="f1_base" pos="-0.015 0.025980762 0" euler="0 0 2.0943951">
        <joint name="f1_proximal" class="proximal"/>
        <geom name="f1_proximal" type="capsule" fromto="0 0 0 0 0 0.05" size="0.009"/>
        <body name="f1_distal" pos="0 0 0.05">
          <joint name="f1_distal" class="distal"/>
          <geom name="f1_distal" type="capsule" fromto="0 0 0 0 0 0.035" size="0.008"/>
          <geom name="f1_tip" type="sphere" pos="0 0 0.035" size="0.009"/>
          <site name="f1_tip" pos="0 0 0.035"/>
        </body>
      </body>

      <body name="f2_base" pos="-0.015 -0.025980762 0" euler="0 0 -2.0943951">
        <joint name="f2_proximal" class="proximal"/>
        <geom name="f2_proximal" type="capsule" fromto="0 0 0 0 0 0.05" size="0.009"/>
        <body name="f2_distal" pos="0 0 0.05">
          <joint name="f2_distal" class="distal"/>
          <geom name="f2_distal" type="capsule" fromto="0 0 0 0 0 0.035" size="0.008"/>
          <geom name="f2_tip" type="sphere" pos="0 0 0.035" size="0.009"/>
          <site name="f2_tip" pos="0 0 0.035"/>
        </body>
      </body>
    </body>
  </worldbody>

  <keyframe>
    <key name="open" qpos="-0.3 0.4 -0.3 0.4 -0.3 0.4"/>
  </keyframe>
</mujoco>
