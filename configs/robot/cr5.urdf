<?xml version="1.0"?>
<!-- Dobot CR5 kinematic chain (no meshes), base_link .. Link6.
     Joint origins follow the Dobot ROS description (robot-stack.md 4.1) without the
     +-0.00034866 m y offsets of joints 3/4: those CAD residues cancel at q = 0 but not in
     general, and dropping them makes the chain exactly the UR-style DH model
     (d1 0.147, a2 0.427, a3 0.357, d4 0.141, d5 0.116, d6 0.105).
     Position limits are the CR5A values; velocity/effort are nominal placeholders
     (~180 deg/s), the planner uses the limits in cr5.yaml. -->
<robot name="cr5">
  <link name="base_link"/>
  <link name="Link1"/>
  <link name="Link2"/>
  <link name="Link3"/>
  <link name="Link4"/>
  <link name="Link5"/>
  <link name="Link6"/>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="Link1"/>
    <origin xyz="0 0 0.147" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28" upper="6.28" velocity="3.14" effort="150"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="Link1"/>
    <child link="Link2"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28" upper="6.28" velocity="3.14" effort="150"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="Link2"/>
    <child link="Link3"/>
    <origin xyz="-0.427 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.792" upper="2.792" velocity="3.14" effort="150"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="Link3"/>
    <child link="Link4"/>
    <origin xyz="-0.357 0 0.141" rpy="0 0 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28" upper="6.28" velocity="3.14" effort="28"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="Link4"/>
    <child link="Link5"/>
    <origin xyz="0 -0.116 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28" upper="6.28" velocity="3.14" effort="28"/>
  </joint>
  <joint name="joint6" type="revolute">
    <parent link="Link5"/>
    <child link="Link6"/>
    <origin xyz="0 0.105 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28" upper="6.28" velocity="3.14" effort="28"/>
  </joint>
</robot>
